# Step 2 (in the air domain): take off, fly over the shore onto the lake, land on the water.
name: tui-fly
world: lake
items:
  - takeoff: {alt: 5}
  - waypoint: {at: [35, 0], alt: 5}
    name: over the water
  - land: {}
    name: land on the water
