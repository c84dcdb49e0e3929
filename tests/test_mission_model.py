"""The plan model: typed items, their MISSION_ITEM_INT encoding, lossless typing, fence and
rally lists, geodesy and the domain of each leg."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.dialect import mavlink
from groundstation.protocols.mission_raw import FENCE, MISSION, RALLY, Item
from missions.model import (
    CMD_SET_DOMAIN,
    ChangeSpeed,
    Domain,
    Fence,
    FenceCircle,
    FencePolygon,
    Hold,
    Home,
    Jump,
    Land,
    Plan,
    RallyPoint,
    RawItem,
    ReturnHome,
    SetDomain,
    Takeoff,
    Waypoint,
    fence_from_items,
    geodetic_to_local,
    infer_domains,
    item_from_mavlink,
    leg_domains,
    local_to_geodetic,
    rally_from_items,
    round_half_away,
)
from sim_backend.world import lake

M = mavlink
NAN = math.nan
HOME = Home(23.0480, 113.4010, 0.5)
WORLD = lake()


def at(east: float, north: float) -> tuple[float, float]:
    """lat, lon of a local point, on MISSION_ITEM_INT's 1e-7 degree grid."""
    lat, lon = local_to_geodetic(east, north, HOME)
    return round(lat * 1e7) / 1e7, round(lon * 1e7) / 1e7


def cross_domain_plan() -> Plan:
    """Shore -> fly over the wall -> land on the lake -> dive -> surface -> home (lake world)."""
    return Plan(items=[
        Waypoint(*at(15, 0), name="shore"),                    # 0 land
        SetDomain(Domain.AIR),                                  # 1
        Takeoff(5.0),                                           # 2
        Waypoint(*at(40, 0), 5.0),                              # 3 air, over water
        Land(),                                                 # 4 onto water -> surface
        SetDomain(Domain.UNDERWATER),                           # 5
        Waypoint.at_depth(*at(60, 0), 1.2, domain=Domain.UNDERWATER),  # 6
        Hold(10.0),                                             # 7
        SetDomain("surface"),                                   # 8
        ChangeSpeed(1.5),                                       # 9
        Jump(3, 1),                                             # 10
        ReturnHome(),                                           # 11
        RawItem(Item(0, 2, 183, 0, 1, 1.0, 1500.0, 0.0, 0.0, 0, 0, 0.0)),  # 12 DO_SET_SERVO
    ], home=HOME, fence=Fence((FencePolygon((at(-10, -70), at(130, -70), at(130, 70),
                                             at(-10, 70))),),
                              (FenceCircle(*at(65, -40), 8.0, inclusion=False),)),
        rally=[RallyPoint(*at(0, 0), 10.0)])


# ---------------------------------------------------------------------- domains
def test_domain_codes_are_the_firmware_numbers() -> None:
    assert [d.code for d in Domain] == [0, 1, 2, 3]
    assert [Domain.from_code(c) for c in range(4)] == list(Domain)
    assert Domain("underwater") is Domain.UNDERWATER
    with pytest.raises(ValueError, match="unknown domain code 7"):
        Domain.from_code(7)


# ---------------------------------------------------------------------- encoding
def test_each_item_encodes_to_its_mavlink_command_and_fields() -> None:
    lat, lon = at(40, 0)
    wp = Waypoint(lat, lon, 5.0, hold_s=2.0, acceptance_m=1.5, pass_m=0.5, yaw_deg=90.0)
    it = wp.to_item(3)
    assert (it.seq, it.command, it.frame, it.current, it.autocontinue) == (
        3, M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 1)
    assert (it.param1, it.param2, it.param3, it.param4) == (2.0, 1.5, 0.5, 90.0)
    assert (it.x, it.y, it.z) == (round(lat * 1e7), round(lon * 1e7), 5.0)

    takeoff = Takeoff(5.0).to_item()
    assert takeoff.command == M.MAV_CMD_NAV_TAKEOFF and (takeoff.x, takeoff.y) == (0, 0)
    assert takeoff.z == 5.0 and math.isnan(takeoff.param4)  # yaw NaN as QGC writes it
    land = Land(*at(30, 0)).to_item()
    assert land.command == M.MAV_CMD_NAV_LAND and land.x != 0
    hold = Hold(10.0).to_item()
    assert (hold.command, hold.param1, hold.x, hold.y) == (M.MAV_CMD_NAV_LOITER_TIME, 10.0, 0, 0)
    assert math.isnan(hold.z)  # hold where it is
    assert ReturnHome().to_item().command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH
    speed = ChangeSpeed(1.5).to_item()
    assert (speed.command, speed.param1, speed.param2, speed.param3) == (
        M.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.5, -1.0)
    jump = Jump(2, 3).to_item()
    assert (jump.command, jump.param1, jump.param2) == (M.MAV_CMD_DO_JUMP, 2.0, 3.0)
    switch = SetDomain(Domain.UNDERWATER).to_item()
    assert (switch.command, switch.param1, switch.frame) == (CMD_SET_DOMAIN, 2.0,
                                                             M.MAV_FRAME_MISSION)


def test_mission_items_number_the_list_and_flag_the_first_current() -> None:
    plan = cross_domain_plan()
    items = plan.mission_items()
    assert [it.seq for it in items] == list(range(len(plan.items)))
    assert [it.current for it in items] == [1] + [0] * (len(items) - 1)
    assert all(it.mission_type == MISSION for it in items)
    plan.current = None
    assert not any(it.current for it in plan.mission_items())


def test_items_coerce_numbers_and_domains() -> None:
    assert Takeoff(5) == Takeoff(5.0) and hash(Takeoff(5)) == hash(Takeoff(5.0))
    assert SetDomain("air").target is Domain.AIR
    assert Waypoint(1, 2, domain="land").domain is Domain.LAND
    assert Waypoint(1.0, 2.0) == Waypoint(1.0, 2.0)  # NaN yaw compares equal
    raw = [RawItem(Item(0, 2, 183, 0, 1, float("nan"), 0, 0, 0, 0, 0, 0.0)) for _ in range(2)]
    assert raw[0] == raw[1] and hash(raw[0]) == hash(raw[1])  # NaN inside the Item too
    with pytest.raises(ValueError, match="whole number"):
        Jump(2.5)
    with pytest.raises(ValueError):
        SetDomain("space")


def test_item_helpers() -> None:
    plan = cross_domain_plan()
    assert plan.items[6].depth_m == pytest.approx(1.2)
    assert plan.items[3].depth_m is None and plan.items[0].has_position
    assert not plan.items[2].has_position  # take off where it is
    assert [it.command for it in plan.items][:3] == [16, CMD_SET_DOMAIN, 22]
    assert plan.items[12].command == 183 and not plan.items[12].has_position
    assert plan.index_of("shore") == 0
    with pytest.raises(ValueError, match="no item named 'pier'"):
        plan.index_of("pier")


# ---------------------------------------------------------------------- lossless typing
def test_from_items_types_what_encodes_back_and_keeps_the_rest_raw() -> None:
    plan = cross_domain_plan()
    back = Plan.from_items(plan.mission_items(), plan.fence_items(), plan.rally_items(), HOME)
    assert back.mission_items() == plan.mission_items()
    assert [type(it) for it in back.items] == [type(it) for it in plan.items]
    assert back.fence == plan.fence and back.rally == plan.rally
    odd = [
        Item(0, 6, 16, 1, 0, 0.0, 0.0, 0.0, NAN, 1, 2, 3.0),   # autocontinue 0
        Item(1, 6, 22, 0, 1, 0.0, 7.0, 0.0, NAN, 0, 0, 5.0),   # takeoff param2 in use
        Item(2, 2, CMD_SET_DOMAIN, 0, 1, 7.0, 0, 0, 0, 0, 0, 0.0),  # no such domain
        Item(3, 2, 177, 0, 1, 1.5, 1.0, 0, 0, 0, 0, 0.0),      # fractional jump target
        Item(4, 1, 16, 0, 1, 0, 0, 0, 0, 12345, -678, -2.5),   # local frame
        Item(5, 2, 20, 0, 1, 0, 0, 0, 0, 0, 0, 1.0),            # RTL with a z
    ]
    typed = Plan.from_items(odd)
    assert all(isinstance(it, RawItem) for it in typed.items)
    assert typed.mission_items() == odd


def test_from_items_refuses_items_of_another_list() -> None:
    with pytest.raises(ValueError, match="mission item 0: mission_type 1"):
        Plan.from_items([Item(0, 0, 5001, 0, 1, 4, 0, 0, 0, 1, 2, 0.0, FENCE)])


def test_current_flag_survives_from_items() -> None:
    items = [Waypoint(1.0, 2.0).to_item(i, int(i == 2)) for i in range(4)]
    plan = Plan.from_items(items)
    assert plan.current == 2 and plan.mission_items() == items
    assert Plan.from_items([]).current == 0


_COMMANDS = [16, 19, 20, 21, 22, 177, 178, CMD_SET_DOMAIN, 183, 205]
_FRAMES = [0, 2, 3, 5, 6, 1]
_params = st.one_of(st.sampled_from([0.0, 1.0, 2.0, 3.0, -1.0, NAN]),
                    st.floats(-1e6, 1e6, allow_nan=False, width=32))


@st.composite
def mission_items(draw) -> list[Item]:
    n = draw(st.integers(0, 8))
    items = []
    for i in range(n):
        frame = draw(st.sampled_from(_FRAMES))
        xy = st.sampled_from([0, 230480000, -1134010000]) | st.integers(-2**31, 2**31 - 1)
        items.append(Item(i, frame, draw(st.sampled_from(_COMMANDS)), int(i == 0),
                          draw(st.sampled_from([1, 1, 0])), *(draw(_params) for _ in range(4)),
                          draw(xy), draw(xy), draw(_params)))
    return items


@settings(max_examples=150, deadline=None, database=None, derandomize=True)
@given(mission_items())
def test_any_mission_list_round_trips_exactly(items: list[Item]) -> None:
    plan = Plan.from_items(items)
    assert plan.mission_items() == items
    for it, item in zip(plan.items, items, strict=True):
        assert it.command == item.command
        assert isinstance(it, RawItem) or item_from_mavlink(it.to_item()) == it


# ---------------------------------------------------------------------- fence, rally
def test_fence_and_rally_lists_are_as_mavsdk_imports_a_plan() -> None:
    plan = cross_domain_plan()
    fence = plan.fence_items()
    assert [it.command for it in fence] == [M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + [
        M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION]
    assert [it.param1 for it in fence] == [4.0] * 4 + [8.0]
    assert {(it.frame, it.mission_type) for it in fence} == {(M.MAV_FRAME_GLOBAL, FENCE)}
    assert [it.current for it in fence] == [1, 0, 0, 0, 0]
    rally = plan.rally_items()
    assert (rally[0].command, rally[0].frame, rally[0].z, rally[0].mission_type) == (
        M.MAV_CMD_NAV_RALLY_POINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 10.0, RALLY)
    assert fence_from_items(fence) == plan.fence and rally_from_items(rally) == plan.rally


def test_broken_fence_lists_are_refused_with_the_item() -> None:
    vertex = Item(0, 0, 5001, 0, 1, 4.0, 0, 0, 0, 1, 2, 0.0, FENCE)
    with pytest.raises(ValueError, match="fence item 0: polygon of 4 vertices is incomplete"):
        fence_from_items([vertex] * 3)
    with pytest.raises(ValueError, match="fence item 1: command 16"):
        fence_from_items([Item(0, 0, 5004, 0, 1, 5.0, 0, 0, 0, 1, 2, 0.0, FENCE),
                          Item(1, 0, 16, 0, 1, 0, 0, 0, 0, 1, 2, 0.0, FENCE)])
    with pytest.raises(ValueError, match="rally item 0: command 16"):
        rally_from_items([Item(0, 0, 16, 0, 1, 0, 0, 0, 0, 1, 2, 0.0, RALLY)])


# ---------------------------------------------------------------------- geodesy
def test_round_half_away_from_zero() -> None:
    assert [round_half_away(v) for v in (0.5, 1.5, 2.5, -0.5, -2.5, 2.4999)] == [
        1, 2, 3, -1, -3, 2]


@settings(max_examples=100, deadline=None, database=None, derandomize=True)
@given(st.floats(-20_000, 20_000), st.floats(-20_000, 20_000),
       st.floats(-80, 80), st.floats(-179, 179))
def test_local_geodetic_round_trip_is_exact(east, north, lat0, lon0) -> None:
    ref = Home(lat0, lon0, 12.0)
    lat, lon = local_to_geodetic(east, north, ref)
    e, n = geodetic_to_local(lat, lon, ref)
    assert e == pytest.approx(east, abs=1e-6) and n == pytest.approx(north, abs=1e-6)


def test_local_frame_agrees_with_the_simulated_world() -> None:
    lat, lon = local_to_geodetic(60.0, -40.0, WORLD)
    north, east, _ = WORLD.from_geodetic(lat, lon, WORLD.origin_alt_m)
    assert (east, north) == (pytest.approx(60.0, abs=1e-3), pytest.approx(-40.0, abs=1e-3))


# ---------------------------------------------------------------------- domains of legs
def test_infer_domains_of_a_cross_domain_plan() -> None:
    plan = cross_domain_plan()
    domains = infer_domains(plan, Domain.LAND, WORLD)
    A, L, U, S = Domain.AIR, Domain.LAND, Domain.UNDERWATER, Domain.SURFACE
    assert domains == [L, A, A, A, S, U, U, U, S, S, S, S, S]


def test_landing_on_land_and_returning_from_the_air() -> None:
    plan = Plan(items=[SetDomain(Domain.AIR), Takeoff(5.0), Land(*at(10, 30)),
                       SetDomain(Domain.AIR), Takeoff(5.0), Waypoint(*at(40, 0), 5.0),
                       ReturnHome(), Hold(5.0)], home=HOME)
    A, L = Domain.AIR, Domain.LAND
    assert infer_domains(plan, world=WORLD) == [A, A, L, A, A, A, A, L]
    # a plan without home is placed at the world's origin
    plan.home = None
    assert infer_domains(plan, world=WORLD)[-1] is L


def test_explicit_domains_are_kept_by_leg_domains_not_by_inference() -> None:
    plan = Plan(items=[Waypoint(*at(15, 0), domain=Domain.SURFACE), Hold(1.0)], home=HOME)
    assert infer_domains(plan, world=WORLD) == [Domain.LAND, Domain.LAND]
    assert leg_domains(plan, world=WORLD) == [Domain.SURFACE, Domain.LAND]
    assert infer_domains(plan, Domain.SURFACE, WORLD) == [Domain.SURFACE] * 2
