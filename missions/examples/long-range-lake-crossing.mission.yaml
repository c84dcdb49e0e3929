# The long-range task of section 6.4 (Fig. "fieldcyc"): leave the start, cross the lake with
# several water-air transitions and legs on the surface, land on the opposite (east) shore,
# then drive back to the start over the bridge (north 50..53) in the land domain.
name: long-range-lake-crossing
world: lake
items:
  - waypoint: {at: [17, 5]}
    name: west shore
  - set_domain: air
  - takeoff: {alt: 5}
  - waypoint: {at: [35, 10], alt: 5}
  - land: {}
    name: first splash-down
  - set_domain: surface
  - waypoint: {at: [50, 25]}
    name: surface leg 1
  - set_domain: air
  - takeoff: {alt: 5}
    name: water-air 1
  - waypoint: {at: [75, 30], alt: 5}
  - land: {}
  - set_domain: surface
  - waypoint: {at: [95, 35]}
    name: surface leg 2
  - set_domain: air
  - takeoff: {alt: 5}
    name: water-air 2
  - waypoint: {at: [127, 40], alt: 5}
    name: over the east shore
  - land: {}
    name: east shore
  - set_domain: land
  - waypoint: {at: [126, 51.5]}
    name: bridge east end
  - waypoint: {at: [14, 51.5]}
    name: bridge west end
  - waypoint: {at: [1, 0]}
    name: home
