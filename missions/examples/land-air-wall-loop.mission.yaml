# The land-air transition loop of section 6.1 (Fig. "exp2"): explore on land to the foot of
# the 10 m wall (east 5..6, north -30..-10), take off and fly over it, land in the search
# area behind it and explore there on wheels (about 40 m), take off again, fly back over the
# wall, land and drive back to the start.
name: land-air-wall-loop
world: lake
items:
  - waypoint: {at: [0, -12]}
    name: explore
  - waypoint: {at: [2.5, -20]}
    name: foot of the wall
  - set_domain: air
  - takeoff: {alt: 13}
    name: over the wall height
  - waypoint: {at: [10, -20], alt: 13}
    name: over the wall
  - land: {}
    name: search area
  - set_domain: land
  - waypoint: {at: [10, -34]}
    name: search
  - waypoint: {at: [16, -34]}
  - waypoint: {at: [16, -14]}
  - waypoint: {at: [10, -14]}
  - set_domain: air
  - takeoff: {alt: 13}
  - waypoint: {at: [1, -6], alt: 13}
    name: back over the wall
  - land: {}
  - set_domain: land
  - waypoint: {at: [0, 0]}
    name: start
