# The TUI walk-through, step 1: drive on land from home to the lakeside.
name: tui-drive
world: lake
items:
  - waypoint: {at: [12, 0]}
    name: lakeside
