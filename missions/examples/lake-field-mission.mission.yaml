# The lake field mission of the paper's section 6.4 (Fig. "field"): drive to the lakeside,
# take off and land on the water, dive toward the lake centre, surface and sail a rectangle,
# come back, water-air transition, land on the shore and drive home.
name: lake-field-mission
world: lake
items:
  - waypoint: {at: [17, 0]}
    name: lakeside
  - set_domain: air
  - takeoff: {alt: 5}
  - waypoint: {at: [35, 0], alt: 5}
    name: over the water
  - land: {}
    name: land on the water
  - set_domain: surface
  - set_domain: underwater
  - waypoint: {at: [70, 0], depth: 1.5}
    name: inspection
  - set_domain: surface
  - waypoint: {at: [70, 10]}
    name: rectangle
  - waypoint: {at: [85, 10]}
  - waypoint: {at: [85, -10]}
  - waypoint: {at: [70, -10]}
  - waypoint: {at: [70, 0]}
  - waypoint: {at: [28, 0]}
    name: back near the start
  - set_domain: air
  - takeoff: {alt: 5}
  - waypoint: {at: [12, 0], alt: 5}
    name: over the shore
  - land: {}
  - set_domain: land
  - waypoint: {at: [1, 0]}
    name: home
