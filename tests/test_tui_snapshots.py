"""SVG snapshots of the TUI fed a fixed Snapshot (no live telemetry, no service), so they
cannot flake. Update with `pytest tests/test_tui_snapshots.py --snapshot-update`."""

from __future__ import annotations

import math

from groundstation.tui.app import WukongApp
from groundstation.tui.history import Series
from groundstation.tui.snapshot import LinkView, RecView, Snapshot, Text
from missions.model import Land, Plan, SetDomain, Takeoff, Waypoint, local_to_geodetic
from sim_backend.world import lake

LINK = LinkView("connected", "", 0.4, 0.0, 180.0, 12.0, False, "sim://", True)
REC = RecView("/home/op/.local/share/wukong-gcs/logs/wukong-20261212-120000.mcap", 1_234_567)


def flying() -> Snapshot:
    track = tuple((e * 1.0, 0.2 * e) for e in range(0, 36, 2))
    return Snapshot(
        seq=1, wall_s=60.0, link=LINK, rec=REC, is_wukong=True, domain="air",
        mode="Air Mission", armed=True, landed="in air", system_status=4, battery_pct=71.0,
        voltage_v=15.6, power_w=905.0, remaining_s=222.0, gps_text="3D fix, 14 sats",
        lat=23.048, lon=113.4013, relative_alt=5.0, groundspeed=3.9, climb=0.1,
        heading_deg=80.0, roll=math.radians(2.0), pitch=math.radians(-6.0),
        yaw=math.radians(80.0), rpm=(7710.0, 7695.0, 7730.0, 7702.0), east=35.0, north=7.0,
        up=5.5, mission_seq=3, mission_total=6,
        modes=("Air Stabilized", "Air Position", "Air Hold", "Air Mission"),
        texts=(Text(1, 1.0, 6, "Armed"), Text(2, 2.0, 6, "Transition to air started")),
        track=track, series=Series((), {}))


def diving_link_lost() -> Snapshot:
    return Snapshot(
        seq=1, wall_s=600.0, link=LinkView("lost", "no heartbeat for 3.2 s", 3.2, 4.5, 0.0,
                                           None, True, "udpin:0.0.0.0:14550", False),
        rec=REC, is_wukong=True, domain="underwater", mode="Underwater Depth Hold",
        armed=True, landed="in air", system_status=5, battery_pct=13.0, voltage_v=14.2,
        power_w=128.0, remaining_s=900.0, charge_state=2, gps_text="submerged",
        relative_alt=-1.2, depth=1.2, groundspeed=0.4, climb=0.0, heading_deg=90.0,
        roll=math.radians(1.0), pitch=0.0, yaw=math.radians(90.0),
        rpm=(352.0, 349.0, 355.0, 350.0), east=70.0, north=0.0, up=-1.2,
        texts=(Text(1, 590.0, 2, "Failsafe: GCS link lost for 10 s, surfacing"),),
        track=((40.0, 0.0), (50.0, 0.0), (60.0, 0.0), (70.0, 0.0)))


def plan() -> Plan:
    world = lake()

    def at(e, n):
        return local_to_geodetic(e, n, world)

    return Plan([Waypoint(*at(17, 0)), SetDomain("air"), Takeoff(5.0),
                 Waypoint(*at(35, 0), 5.0), Land(), SetDomain("surface"),
                 SetDomain("underwater"), Waypoint(*at(70, 0), -1.5)], name="lake-field")


def make_app(snapshot: Snapshot, with_plan: bool = False) -> WukongApp:
    app = WukongApp("sim://", None, start_service=False)

    async def on_ready() -> None:
        if with_plan:
            app.part("#mission").set_plan(plan(), path="lake-field.mission.yaml")
            app._plan_to_map()
        app.apply_snapshot(snapshot)

    app.on_ready_hook = on_ready
    return app


async def _prepare(pilot) -> None:
    await pilot.app.on_ready_hook()
    await pilot.pause()


def test_snapshot_flying_100x30(snap_compare):
    async def before(pilot):
        await _prepare(pilot)

    assert snap_compare(make_app(flying(), with_plan=True), terminal_size=(100, 30),
                        run_before=before)


def test_snapshot_link_lost_diving_80x24(snap_compare):
    async def before(pilot):
        await _prepare(pilot)

    assert snap_compare(make_app(diving_link_lost()), terminal_size=(80, 24),
                        run_before=before)


def test_snapshot_mission_table_100x30(snap_compare):
    async def before(pilot):
        await _prepare(pilot)
        await pilot.press("3")
        await pilot.pause()

    assert snap_compare(make_app(flying(), with_plan=True), terminal_size=(100, 30),
                        run_before=before)


def test_snapshot_domain_confirmation_80x24(snap_compare):
    async def before(pilot):
        await _prepare(pilot)
        await pilot.press("L")  # flying at 5 m: the preview shows the refusal
        await pilot.pause()

    assert snap_compare(make_app(flying()), terminal_size=(80, 24), run_before=before)
