"""`sim scenario NAME --log OUT.mcap`: a section-6 experiment recorded like a live session.

The scenarios drive the simulated vehicle directly (no MAVLink), and each one samples its
slow loop with `base.Recorder`. While the scenario runs, its module's `Recorder` is swapped
for a subclass that, for every sample the scenario itself keeps:

- asks the firmware's own telemetry scheduler (`Firmware(vehicle).telemetry`, the streams
  and rates of a live link) for what is due, packs it, and feeds the bytes through the
  ground station's codec into the MCAP recorder, stamped with the simulated clock;
- writes the sample on `/sim/truth` (every column of the scenario's recorder, plus the air
  controller's sub-mode), so `log report` can compute the scenario's metrics from the log.

The firmware object only builds telemetry here: its commander and navigator are not
stepped (the scenario, not a GCS, is in charge; the link-loss failsafe would fire otherwise).
The recording also gets the parameters (metadata), the planned path as a QGroundControl
`.plan` attachment and the scenario's own result as `scenario.json`.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from groundstation.link.codec import MavlinkCodec
from groundstation.telemetry.recorder import McapRecorder
from sim_backend.firmware.runtime import Firmware
from sim_backend.scenarios import scenario_module
from sim_backend.scenarios.base import COLS, resolve
from sim_backend.scenarios.land_cruise import route
from sim_backend.world import lake

TRUTH_NAMES = {"t": "sim_t", "n": "north", "e": "east", "d": "down", "power": "power_w"}
NO_VEHICLE = {"thrust-curves"}


def planned_path(name: str, s: Mapping[str, float]) -> list[tuple[float, float, float]]:
    """The path the scenario commands, (north, east, down) in the world frame; empty for the
    station-keeping ones. Kept in step with sim_backend/scenarios/*.py."""
    if name == "land-cruise":
        return [(n, e, 0.0) for n, e in route(s["length_m"], s["width_m"])]
    if name == "air-square":
        n0, e0, side, down = 0.0, -8.0, s["side_m"], -s["altitude_m"]
        return [(n0, e0, down), (n0 + side, e0, down), (n0 + side, e0 - side, down),
                (n0, e0 - side, down), (n0, e0, down)]
    if name == "land-air":
        down = -s["altitude_m"]
        return [(-20.0, -15.0, 0.0), (-20.0, 2.0, 0.0), (-20.0, 2.0, down), (-20.0, 12.0, down),
                (-20.0 + s["drive_on_m"], 12.0, 0.0)]
    if name == "water-air":
        return [(0.0, 60.0, 0.0), (0.0, 75.0, 0.0)]
    if name == "field-mission":
        alt = -s["flight_alt_m"]
        return [(0.0, 0.0, 0.0), (0.0, 17.0, 0.0), (0.0, 35.0, alt), (0.0, 70.0, s["dive_depth"]),
                (10.0, 70.0, 0.0), (10.0, 85.0, 0.0), (-10.0, 85.0, 0.0), (-10.0, 70.0, 0.0),
                (0.0, 70.0, 0.0), (0.0, 28.0, 0.0), (0.0, 12.0, alt), (0.0, 1.0, 0.0)]
    return []


def plan_json(world, path: list[tuple[float, float, float]]) -> bytes:
    """A minimal QGroundControl plan: one NAV_WAYPOINT per path point (frame 3, relative)."""
    items = []
    for i, (n, e, d) in enumerate(path, start=1):
        lat, lon, _ = world.to_geodetic(n, e, 0.0)
        items.append({"type": "SimpleItem", "doJumpId": i, "command": 16, "frame": 3,
                      "autoContinue": True, "params": [0, 0, 0, None, lat, lon, -d]})
    lat0, lon0, alt0 = world.to_geodetic(0.0, 0.0, 0.0)
    doc = {"fileType": "Plan", "version": 1, "groundStation": "wukong-gcs",
           "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2,
                       "cruiseSpeed": 1, "hoverSpeed": 5,
                       "plannedHomePosition": [lat0, lon0, alt0], "items": items},
           "geoFence": {"version": 2, "circles": [], "polygons": []},
           "rallyPoints": {"version": 2, "points": []}}
    return json.dumps(doc, indent=2).encode()


class _Tap:
    """Telemetry and truth of one vehicle into the recorder, per slow-loop sample."""

    def __init__(self, vehicle, recorder: McapRecorder, cols: tuple[str, ...]) -> None:
        self.vehicle = vehicle
        self.recorder = recorder
        self.firmware = Firmware(vehicle)
        self.codec = MavlinkCodec(clock_ns=lambda: vehicle.t_ns)
        self.keys = [TRUTH_NAMES.get(c, c) for c in cols]

    def sample(self, row: tuple) -> None:
        v, fw = self.vehicle, self.firmware
        if fw.telemetry.any_due(v.t):
            fw.publish()  # the telemetry encodes from the state the firmware publishes to it
            for msg in fw.telemetry.due(v.t):
                fw.send(msg)
        for msg in self.codec.feed(fw.take_output()):
            self.recorder.record(msg)
        truth: dict[str, Any] = {}
        for key, value in zip(self.keys, row, strict=True):
            if isinstance(value, int):  # bool included
                truth[key] = value
            else:
                value = float(value)
                truth[key] = value if math.isfinite(value) else None
        truth["domain"] = int(row[1])
        truth["air_sub"] = str(v.air.sub)
        self.recorder.record_truth(v.t_ns, truth)


@contextlib.contextmanager
def _tapped(module, recorder: McapRecorder) -> Iterator[list[_Tap]]:
    """Swap the scenario module's Recorder for one that also records (restored after)."""
    base_recorder = module.Recorder
    taps: list[_Tap] = []

    class LoggingRecorder(base_recorder):  # type: ignore[misc, valid-type]
        def __init__(self, vehicle) -> None:
            super().__init__(vehicle)
            self._tap = _Tap(vehicle, recorder, COLS)
            taps.append(self._tap)

        def on_sample(self, s) -> None:
            super().on_sample(s)
            self._tap.sample(self.rows[-1])

    module.Recorder = LoggingRecorder
    try:
        yield taps
    finally:
        module.Recorder = base_recorder


def run_scenario_logged(name: str, settings: Mapping[str, str | float], world,
                        out_path: str | Path):
    """Run the scenario and record it to `out_path`; returns the scenario's Result."""
    module = scenario_module(name)
    if name in NO_VEHICLE:
        raise ValueError(f"scenario {name} runs no vehicle: there is nothing to --log")
    resolved = resolve(module.SETTINGS, settings)
    recorder = McapRecorder.open(out_path, flush_interval_s=None, fsync=False)
    try:
        with _tapped(module, recorder) as taps:
            result = module.run(resolved, world)
        the_world = world if world is not None else lake()
        if taps:
            v = taps[0].vehicle
            recorder.set_parameters({p: float(v.params[p]) for p in v.params})
            recorder.set_vehicle_info({"autopilot": "wukong-sim", "scenario": name,
                                       "world": the_world.name if world is None else ""})
        end_ns = taps[0].vehicle.t_ns if taps else None
        path = planned_path(name, resolved)
        if path:
            recorder.add_attachment("mission-0001.plan", "application/vnd.qgroundcontrol.plan+json",
                                    plan_json(the_world, path), time_ns=end_ns)
        doc = {"scenario": name, "settings": resolved, "metrics": _clean(result.metrics),
               "paper": result.paper, "notes": result.notes, "path": path}
        recorder.add_attachment("scenario.json", "application/json",
                                json.dumps(doc).encode(), time_ns=end_ns)
    finally:
        recorder.close()
    if recorder.error is not None:
        raise OSError(f"{out_path}: {recorder.error}")
    return result


def _clean(metrics: Mapping[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in metrics.items()}
