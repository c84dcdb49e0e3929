# Step 3 (in the underwater domain): swim east at 1.2 m depth and hold there.
name: tui-dive
world: lake
items:
  - waypoint: {at: [45, 0], depth: 1.2}
    name: dive point
  - hold: {seconds: 8}
