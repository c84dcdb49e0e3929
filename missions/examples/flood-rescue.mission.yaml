# The flood rescue of the paper's Fig. 2 and section 6.3: fly from the start to the flooded
# building (east 60..70, north -45..-35, walls 8 m high), land on the water outside its west
# wall, dive to the submerged doorway (north -41..-39, 0.4..2.0 m under water), swim through
# it, surface inside the building and hold there to search.
name: flood-rescue
world: lake
items:
  - set_domain: air
  - takeoff: {alt: 10}
  - waypoint: {at: [52, -40], alt: 10}
    name: before the building
  - land: {}
    name: land on the water
  - set_domain: surface
  - set_domain: underwater
  - waypoint: {at: [53, -40], depth: 1.2}
    name: dive at the doorway
  - waypoint: {at: [57, -40], depth: 1.2}
    name: line up
  - waypoint: {at: [65, -40], depth: 1.2}
    name: through the doorway
  - set_domain: surface
    name: surface inside
  - hold: {seconds: 20}
    name: search
