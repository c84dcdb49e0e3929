"""The TUI's logic without the UI: formatting, the map projection, bounded history, the plan
editor, and the interlock preview cross-checked against the firmware over sim://."""

from __future__ import annotations

import asyncio
import math
import re

import pytest

from groundstation.dialect import CMD_SET_DOMAIN, Domain, mavlink
from groundstation.plugins.sim import SimLink, make_firmware
from groundstation.protocols.commands import CommandClient
from groundstation.protocols.errors import CommandDenied
from groundstation.protocols.mission_raw import MissionClient
from groundstation.tui import format as fmt
from groundstation.tui import interlocks
from groundstation.tui import projection as pj
from groundstation.tui.history import History
from groundstation.tui.keyboard_sticks import STEP, KeyboardSticks, applies
from groundstation.tui.plan_edit import EditError, PlanEditor
from groundstation.tui.snapshot import Snapshot
from groundstation.tui.widgets.status import status_line, vehicle_lines, warnings
from groundstation.vehicle_state import VehicleState
from missions.model import Hold, Jump, Land, Plan, SetDomain, Takeoff, Waypoint, local_to_geodetic
from sim_backend.world import lake

M = mavlink


# --------------------------------------------------------------------------- format
def test_format_numbers_durations_sizes():
    assert fmt.num(math.nan) == "--"
    assert fmt.num(None) == "--"
    assert fmt.num(3.14159, ".2f", "m") == "3.14 m"
    assert fmt.duration(42) == "42s"
    assert fmt.duration(250) == "4m10s"
    assert fmt.duration(3900) == "1h05m"
    assert fmt.duration(math.inf) == "inf"
    assert fmt.duration(math.nan) == "--"
    assert fmt.size(999) == "999 B"
    assert fmt.size(1_234_567) == "1.2 MB"
    assert fmt.severity(2) == "CRIT" and fmt.severity(6) == "INFO"
    assert fmt.altitude_or_depth(-1.2, 1.2) == ("Depth", "1.20 m")
    assert fmt.altitude_or_depth(10.0, None) == ("Alt", "10.0 m")
    assert [fmt.heading_arrow(h) for h in (0, 90, 180, 270, 359)] == ["^", ">", "v", "<", "^"]
    assert fmt.progress_bar(50, 10) == "[#####.....]"
    assert fmt.landed("underwater", "in air") == "under water"
    assert fmt.landed("surface", "on ground") == "afloat"
    assert fmt.landed("air", "in air") == "in air"


def test_snapshot_texts_for_panels():
    s = Snapshot(domain="underwater", relative_alt=-1.2, depth=1.2, gps_text="submerged",
                 battery_pct=12.0, voltage_v=14.1, power_w=128.0, armed=True,
                 transitioning=True, transition_pct=40)
    rows = dict(vehicle_lines(s))
    assert rows["Depth"] == "1.20 m"
    assert rows["GPS"] == "submerged"
    assert "UNDERWATER" in rows["Domain"] and rows["Switch"] == "[####......] 40%"
    assert rows["Armed"] == "ARMED"
    assert any(w.startswith("LOW BATTERY 12") for w in warnings(s))
    lost = Snapshot(link=Snapshot().link.__class__(state="lost", heartbeat_age_s=4.0),
                    system_status=5)
    assert warnings(lost)[0] == "LINK LOST: no heartbeat for 4 s"
    assert warnings(lost)[1].startswith("FAILSAFE")
    assert "LINK LOST" in status_line(lost).plain


# --------------------------------------------------------------------------- projection
def test_projection_round_trip_zoom_pan():
    v = pj.View(50.0, 0.0, 2.0)
    w, h = 60, 20
    col, row = v.to_cell(50.0, 0.0, w, h)
    assert (col, row) == (30, 10)
    e, n = v.cell_center(col, row, w, h)
    assert v.to_cell(e, n, w, h) == (col, row)
    # north is up, east is right; a row spans twice a column's metres
    assert v.to_cell(50.0, 4.0, w, h)[1] == row - 1
    assert v.to_cell(52.0, 0.0, w, h)[0] == col + 1
    assert v.to_cell(1e6, 0.0, w, h) is None
    assert v.zoom(2.0).m_per_col == pytest.approx(1.0)
    assert v.pan(10, 0).center_e == pytest.approx(70.0)
    fitted = pj.fit([(0, 0), (100, 50)], 50, 20)
    assert fitted.to_cell(0, 0, 50, 20) is not None
    assert fitted.to_cell(100, 50, 50, 20) is not None


def test_background_shows_lake_bridge_wall_and_building():
    world = lake()
    v = pj.fit([(-10.0, -65.0), (125.0, 65.0)], 60, 20, margin=1.0)
    grid = pj.background(world, v, 60, 20)
    flat = "".join("".join(r) for r in grid)
    for ch in (pj.WATER, pj.DEEP, pj.LAND, pj.BRIDGE, pj.OBSTACLE):
        assert ch in flat, ch
    col, row = v.to_cell(70.0, 0.0, 60, 20)  # inside the deep pool
    assert grid[row][col] == pj.DEEP
    col, row = v.to_cell(5.5, -20.0, 60, 20)  # the 1 m wall stays visible at 2+ m/col
    assert grid[row][col] == pj.OBSTACLE
    col, row = v.to_cell(-5.0, 0.0, 60, 20)
    assert grid[row][col] == pj.LAND


# --------------------------------------------------------------------------- history
def test_history_is_bounded():
    h = History(track_len=100, series_len=50, min_step_m=0.5, period_s=0.1)
    for i in range(10_000):
        h.add_position(i * 1.0, 0.0)
        h.add_sample(i * 0.2, alt=float(i), power=1.0)
    assert len(h.track_points()) == 100
    s = h.series()
    assert len(s.t) == 50 and len(s.values["alt"]) == 50
    assert s.values["alt"][-1] == 9999.0
    h2 = History(min_step_m=1.0)
    for _ in range(100):
        h2.add_position(0.0, 0.0)  # standing still adds one point
    assert len(h2.track_points()) == 1
    assert not h2.add_sample(0.0) or not h2.add_sample(0.01)  # at most one per period


# --------------------------------------------------------------------------- interlocks
def _sit(**kw) -> interlocks.Situation:
    base = dict(domain="land", transitioning=False, over_water=False, height_m=0.0,
                flying=False)
    base.update(kw)
    return interlocks.Situation(**base)


def test_interlock_rules():
    r = interlocks.refusal
    assert r(_sit(), "air") is None
    assert r(_sit(), "land") is None
    assert r(_sit(), "underwater") == "cannot switch to underwater: not in water"
    assert r(_sit(transitioning=True), "air") == "a domain transition is already running"
    flying = _sit(domain="air", height_m=5.0, flying=True)
    assert r(flying, "land").startswith("cannot switch to land 5.0 m above ground")
    assert r(flying, "surface") == "cannot switch to surface: not in water"
    on_water = _sit(domain="air", over_water=True, height_m=-0.05)
    assert r(on_water, "land") == "cannot switch to land over water"
    assert r(on_water, "surface") is None and r(on_water, "underwater") is None
    hovering_over_water = _sit(domain="air", over_water=True, height_m=3.0, flying=True)
    assert r(hovering_over_water, "surface") == "cannot switch to surface: not in water"
    assert r(_sit(domain="surface", over_water=True), "land") == (
        "cannot switch to land over water")


def _numbers(text: str | None) -> str | None:
    return None if text is None else re.sub(r"\d+\.\d+", "N", text)


class _Lockstep:
    """The firmware in-process, stepped as fast as it goes, through bytes only."""

    def __init__(self) -> None:
        self.fw = make_firmware("sim://?seed=3")
        self.link = SimLink(self.fw, speedup=None)
        self.state = VehicleState()
        self.link.bus.subscribe(self.state.handle)
        self.world = lake()

    def situation(self) -> interlocks.Situation:
        st = self.state
        north, east, down = self.world.from_geodetic(st.lat, st.lon, st.alt_amsl)
        return interlocks.situation(st.domain, st.transitioning, st.landed_state, -down,
                                    self.world.is_water(east, north),
                                    self.world.bed_height(east, north))

    async def until(self, cond, sim_s: float, what: str) -> None:
        t_end = self.fw.vehicle.t + sim_s
        while not cond():
            assert self.fw.vehicle.t < t_end, f"not reached in {sim_s} s simulated: {what}"
            await asyncio.sleep(0.01)

    async def compare(self, client: CommandClient) -> list[str]:
        """Every target's firmware answer against the preview; denials over the wire."""
        checked = []
        sit = self.situation()
        for target in Domain:
            predicted = interlocks.refusal(sit, target)
            st = self.state
            north, east, down = self.world.from_geodetic(st.lat, st.lon, st.alt_amsl)
            shared = interlocks.preview(self.world, dict(st.params), sit, east, north, -down,
                                        target)
            assert _numbers(shared) == _numbers(predicted), (target, sit, shared)
            fw_reason = self.fw.vehicle.domain_switch_refusal(target)
            assert _numbers(predicted) == _numbers(fw_reason), (target, sit, fw_reason)
            if fw_reason is not None:
                with pytest.raises(CommandDenied) as info:
                    await client.long(CMD_SET_DOMAIN, target.code)
                reason = info.value.reason.removeprefix("Domain switch denied: ")
                assert _numbers(reason) == _numbers(predicted), info.value
            checked.append(f"{sit.domain}->{target}: {predicted}")
        return checked


def test_interlock_preview_matches_firmware_over_sim():
    async def main() -> list[str]:
        sim = _Lockstep()
        runner = asyncio.get_running_loop().create_task(sim.link.run())
        client = CommandClient(sim.link, timeout_s=2.0)
        st = sim.state
        try:
            await sim.until(lambda: st.domain == "land" and st.gps_fix >= 3
                            and math.isfinite(st.lat), 30, "GPS fix on land")
            checked = await sim.compare(client)  # on land at home
            await client.long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            await client.long(CMD_SET_DOMAIN, Domain.AIR.code)  # waits for the final ACK
            await sim.until(lambda: st.domain == "air" and not st.transitioning, 30, "air")
            await client.long(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                              math.nan)
            await sim.until(lambda: st.relative_alt > 2.0 and st.landed_state == "in air",
                            30, "airborne")
            checked += await sim.compare(client)  # flying over land
            lat, lon = local_to_geodetic(40.0, 0.0, sim.world)
            plan = Plan([Waypoint(lat, lon, 3.0), Land()])
            await MissionClient(sim.link).upload(plan.mission_items())
            await client.long(M.MAV_CMD_MISSION_START, 0, 0)
            await sim.until(lambda: st.landed_state == "on ground" and
                            sim.situation().over_water, 120, "landed on the lake")
            checked += await sim.compare(client)  # floating on the water in the air domain
            return checked
        finally:
            sim.link.stop()
            await runner

    checked = asyncio.run(main())
    assert len(checked) == 12
    assert "air->land: cannot switch to land over water" in checked
    assert any(c.startswith("air->land: cannot switch to land") and "above ground" in c
               for c in checked)


# --------------------------------------------------------------------------- plan editor
def _editor():
    return PlanEditor(world=lake())


def test_plan_editor_parse_and_text_round_trip():
    ed = _editor()
    wp = ed.parse("wp e=40 n=-5 alt=5 hold=2 name=shore")
    assert isinstance(wp, Waypoint) and wp.alt_m == 5.0 and wp.hold_s == 2.0
    e, n = ed.local(wp.lat, wp.lon)
    assert (round(e, 6), round(n, 6)) == (40.0, -5.0)
    assert ed.parse(ed.to_text(wp)) == wp
    deep = ed.parse("wp e=60 n=0 depth=1.2 leg=underwater")
    assert deep.depth_m == pytest.approx(1.2) and deep.domain == "underwater"
    assert ed.parse(ed.to_text(deep)) == deep
    assert ed.parse("takeoff 5") == Takeoff(5.0)
    assert ed.parse("hold 10") == Hold(10.0)
    assert ed.parse("domain air") == SetDomain("air")
    assert ed.parse("jump to=2 repeat=3") == Jump(2, 3)
    for bad, why in (("fly e=1 n=2", "unknown kind"), ("wp e=1", "both e= and n="),
                     ("wp e=1 n=x", "n: not a number"), ("domain sky", "not a domain"),
                     ("wp e=1 n=1 depth=-2", "depth: must be positive"),
                     ("takeoff", "takeoff needs alt"), ("wp", "needs a position"),
                     ("return e=1 n=1", "has no position"), ("wp e=1 n=1 foo=2", "foo")):
        with pytest.raises(EditError, match=why):
            ed.parse(bad)


def test_plan_editor_edits_keep_jump_targets():
    ed = _editor()
    for text in ("wp e=10 n=0", "domain air", "takeoff 5", "wp e=40 n=0 alt=5", "land",
                 "jump to=3 repeat=1"):
        ed.append(ed.parse(text))
    assert ed.plan.items[5] == Jump(3, 1)
    ed.insert(0, ed.parse("hold 5"))  # everything shifts down by one
    assert ed.plan.items[6].target == 4
    ed.delete(1)  # an item before the target
    assert ed.plan.items[5].target == 3
    target_item = ed.plan.items[3]
    new = ed.move(3, -1)  # the target itself moves up
    assert new == 2 and ed.plan.items[2] is target_item
    assert ed.plan.items[5].target == 2
    rows = ed.rows("land")
    assert [r.index for r in rows] == list(range(6))
    assert rows[2].command == "wp" and rows[2].domain == "air" and rows[2].height == "5.0 m"
    assert rows[0].command == "hold 5 s"
    assert ed.dirty


def test_keyboard_sticks_step_clamp_and_centre():
    s = KeyboardSticks()
    for _ in range(6):  # more presses than full stick: clamped
        s = s.nudge("i")
    assert s.forward == 1.0 and s.manual_control() == (1000, 0, 500, 0)
    s = s.nudge("l").nudge("k")
    assert s.forward == 1.0 - STEP and s.yaw == STEP
    assert s.manual_control() == (750, 0, 500, 250)
    assert s.nudge("b").centred and KeyboardSticks().manual_control() == (0, 0, 500, 0)
    assert applies("Land Manual") and applies("Underwater Depth Hold")
    assert not applies("Land Mission")
