"""The emulated firmware's MAVLink protocol, in-process and deterministic.

A `Firmware` on a fake link clock, one GCS (255/190) packing frames with pymavlink's
`development` dialect; everything the firmware writes goes through a strict (non-robust)
parser (tests/wire.py `InProc`). One `pump` is one 20 ms slow period.
"""

from __future__ import annotations

import hashlib
import math
import random
import struct
import time

import pytest
from pymavlink.dialects.v20 import development as mavlink
from wire import (
    CMD_SET_DOMAIN,
    GCS_COMPID,
    GCS_SYSID,
    InProc,
    command_long,
    decode_mode,
    gcs_heartbeat,
    gcs_mav,
    item_key,
    param_set,
    statustexts,
    waypoint_items,
)

from sim_backend.firmware.runtime import Firmware
from sim_backend.firmware.sequencer import Domain
from sim_backend.vehicle import SimVehicle

M = mavlink
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = M.MAV_CMD_DO_SET_MODE
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
AUTO, AUTO_LOITER, AUTO_MISSION, AUTO_RTL = 4, 3, 4, 5
FORCE = 21196


def frames(raw: bytes) -> list[bytes]:
    """Split a byte stream into MAVLink 2 frames; fails on anything between frames."""
    out, i = [], 0
    while i < len(raw):
        assert raw[i] == 0xFD, f"byte {i} is 0x{raw[i]:02x}, not a MAVLink 2 start"
        assert i + 10 <= len(raw), "truncated header at the end of the stream"
        length = 12 + raw[i + 1] + (13 if raw[i + 2] & 1 else 0)
        out.append(raw[i:i + length])
        i += length
    assert i == len(raw), "truncated frame at the end of the stream"
    return out


def signature_ok(frame: bytes, key: bytes) -> bool:
    return hashlib.sha256(key + frame[:-6]).digest()[:6] == frame[-6:]


def arm(h: InProc, force: bool = False) -> None:
    ack = h.command(ARM, 1, FORCE if force else 0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (ack, h.texts())


def mode_of(h: InProc) -> tuple[int, int, int, bool]:
    hb = h.heartbeat()
    assert hb is not None
    return decode_mode(hb.custom_mode)


def last(h: InProc, mtype: str):
    return next(m for m in reversed(h.log) if m.get_type() == mtype)


def land_waypoints(h: InProc, points: list[tuple[float, float]]) -> list:
    """NAV_WAYPOINT items at (north, east) metres of the world, relative altitude 0."""
    w = h.fw.vehicle.world
    _, _, home_down = h.fw.commander.home_ned
    out = []
    for seq, (north, east) in enumerate(points):
        lat, lon, _ = w.to_geodetic(north, east, home_down)
        out.append(h.mav.mission_item_int_encode(
            1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
            int(seq == 0), 1, 0.0, 0.0, 0.0, math.nan, int(round(lat * 1e7)),
            int(round(lon * 1e7)), 0.0, 0))
    return out


# --------------------------------------------------------------------------- standard modes


@pytest.mark.parametrize("domain", list(Domain))
def test_available_modes_of_each_domain(domain):
    starts = {Domain.AIR: ((0, 0), None), Domain.LAND: ((0, 0), None),
              Domain.UNDERWATER: ((0, 70), 0.07), Domain.SURFACE: ((0, 60), 0.02)}
    ne, down = starts[domain]
    h = InProc(SimVehicle(domain=domain, start_ne=ne, start_down=down))
    ack = h.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    modes = [m for m in h.log if m.get_type() == "AVAILABLE_MODES"]
    assert modes, "no AVAILABLE_MODES"
    n = modes[0].number_modes
    assert n >= 4 and all(m.number_modes == n for m in modes)
    assert sorted(m.mode_index for m in modes) == list(range(1, n + 1))
    prefix = {Domain.AIR: "Air ", Domain.LAND: "Land ", Domain.UNDERWATER: "Underwater ",
              Domain.SURFACE: "Surface "}[domain]
    names = [m.mode_name for m in modes]
    assert all(name.startswith(prefix) and len(name) > len(prefix) for name in names), names
    assert f"{prefix}Mission" in names and f"{prefix}Return" in names
    assert len(set(names)) == n
    assert all(m.custom_mode & 0xFF == int(domain) for m in modes)
    assert len({m.custom_mode for m in modes}) == n
    # the heartbeat's mode is one of them
    assert mode_of(h)[:2] in {decode_mode(m.custom_mode)[:2] for m in modes}
    # one mode by its 1-based index
    h.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 2)
    again = [m for m in h.log if m.get_type() == "AVAILABLE_MODES"][n:]
    assert [(m.mode_index, m.mode_name) for m in again] == [(2, names[1])]


def test_modes_monitor_seq_changes_with_the_domain():
    h = InProc()
    before = h.wait("AVAILABLE_MODES_MONITOR", seconds=6).seq
    acks = h.final_ack(CMD_SET_DOMAIN, Domain.AIR)
    assert acks[-1].result == M.MAV_RESULT_ACCEPTED
    after = h.wait("AVAILABLE_MODES_MONITOR", seconds=6).seq
    assert after != before
    h.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
    names = [m.mode_name for m in h.log if m.get_type() == "AVAILABLE_MODES"]
    assert names and all(n.startswith("Air ") for n in names)


# --------------------------------------------------------------------------- signing


KEY = hashlib.sha256(b"wukong-omni test passphrase").digest()


def signed_pair() -> InProc:
    return InProc(signing_key=KEY, client_key=KEY)


def test_unsigned_and_wrongly_signed_frames_change_nothing():
    h = signed_pair()
    assert h.get_param("NAV_ACC_RAD") == pytest.approx(1.0)
    unsigned = gcs_mav()
    wrong_key = gcs_mav(hashlib.sha256(b"not the key").digest())
    t0 = time.monotonic()
    for i in range(1000):
        for mav in (unsigned, wrong_key):
            h.send_bytes(param_set(mav, "NAV_ACC_RAD", 7.0).pack(mav))
            h.send_bytes(command_long(mav, ARM, 1, FORCE).pack(mav))
            h.send_bytes(gcs_heartbeat(mav).pack(mav))
        # the right key but a damaged signature, and a damaged timestamp
        good = bytearray(param_set(h.mav, "NAV_ACC_RAD", 7.0).pack(h.mav))
        good[-1 - i % 6] ^= 1 << (i % 8)
        h.send_bytes(bytes(good))
        good = bytearray(command_long(h.mav, ARM, 1, FORCE).pack(h.mav))
        good[-7 - i % 6] ^= 1 << (i % 8)
        h.send_bytes(bytes(good))
        if i % 100 == 0:
            h.pump()
    assert time.monotonic() - t0 < 20
    out = h.pump(5)
    assert not [m for m in out if m.get_type() in ("COMMAND_ACK", "PARAM_VALUE")]
    assert h.fw.signing.rejected_unsigned >= 3000 and h.fw.signing.rejected_bad >= 3000
    assert h.get_param("NAV_ACC_RAD") == pytest.approx(1.0)
    assert not h.fw.vehicle.armed
    hb = h.heartbeat()
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # no heartbeat got through either: the link-loss timer never started
    assert h.fw.commander.last_gcs_heartbeat is None


def test_replayed_signed_frame_is_refused():
    h = signed_pair()
    captured = h.send(param_set(h.mav, "NAV_ACC_RAD", 3.0))
    assert h.wait("PARAM_VALUE", lambda m: m.param_id == "NAV_ACC_RAD").param_value == 3.0
    assert h.set_param("NAV_ACC_RAD", 4.0) == 4.0
    h.send_bytes(captured)  # the old frame, bit for bit: signature valid, timestamp stale
    out = h.pump(3)
    assert not [m for m in out if m.get_type() == "PARAM_VALUE"]
    assert h.get_param("NAV_ACC_RAD") == 4.0
    assert h.fw.signing.rejected_replay == 1
    # the same frame twice in a row is a replay as well
    frame = h.send(param_set(h.mav, "NAV_ACC_RAD", 5.0))
    h.pump()
    h.send_bytes(frame)
    h.pump()
    assert h.fw.signing.rejected_replay == 2
    assert h.get_param("NAV_ACC_RAD") == 5.0


def test_forged_future_timestamp_does_not_lock_the_gcs_out():
    h = signed_pair()
    forger = gcs_mav(hashlib.sha256(b"attacker").digest())
    forger.signing.timestamp = 2**47  # far future, same link id and system as the GCS
    h.send_bytes(param_set(forger, "NAV_ACC_RAD", 9.0).pack(forger))
    h.pump()
    assert h.set_param("NAV_ACC_RAD", 2.0) == 2.0
    arm(h)
    assert h.fw.vehicle.armed


def test_signed_gcs_works_and_everything_the_firmware_sends_is_signed():
    h = signed_pair()
    assert h.set_param("NAV_ACC_RAD", 6.5) == 6.5
    arm(h)
    h.run(3)
    raw = frames(bytes(h.raw))
    assert len(raw) > 100
    assert all(f[2] & 1 for f in raw), "an unsigned frame from a signing firmware"
    assert all(signature_ok(f, KEY) for f in raw)
    assert all(f[-13] == 0 for f in raw)  # link id 0
    stamps = [struct.unpack("<Q", f[-12:-6] + b"\0\0")[0] for f in raw]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert all(m._signed for m in h.log)
    wrong = hashlib.sha256(b"other").digest()
    assert not any(signature_ok(f, wrong) for f in raw[:50])


def test_setup_signing_enables_signing_for_later_frames():
    h = InProc()
    assert h.set_param("NAV_ACC_RAD", 2.0) == 2.0
    h.send(h.mav.setup_signing_encode(1, 1, list(KEY), 0))
    h.pump()
    assert "Signing enabled" in h.texts()
    h.send(param_set(h.mav, "NAV_ACC_RAD", 8.0))  # unsigned now: ignored
    h.pump(2)
    assert h.fw.store.params["NAV_ACC_RAD"] == 2.0
    signed = gcs_mav(KEY)
    h.send_bytes(param_set(signed, "NAV_ACC_RAD", 8.0).pack(signed))
    h.pump()
    assert h.fw.store.params["NAV_ACC_RAD"] == 8.0


# --------------------------------------------------------------------------- link-loss failsafe


def start_link_loss(h: InProc, timeout_s: float = 2.0) -> None:
    h.heartbeats = True
    assert h.set_param("COM_DL_LOSS_T", timeout_s) == timeout_s
    h.pump()  # the first GCS heartbeat: the link-loss timer runs from here
    assert h.fw.commander.last_gcs_heartbeat is not None


def lose_link(h: InProc, timeout_s: float = 2.0):
    """Stop the GCS heartbeats; returns the first CRITICAL HEARTBEAT, checks the STATUSTEXT."""
    since = len(h.log)
    h.heartbeats = False
    t0 = h.clock.t
    hb = h.wait("HEARTBEAT", lambda m: m.system_status == M.MAV_STATE_CRITICAL,
                timeout_s + 3.0)
    assert hb is not None, "system_status never became CRITICAL"
    assert h.clock.t - t0 <= timeout_s + 2.1
    texts = h.texts(since)
    assert any("link lost" in t for t in texts), texts
    alarm = [m for m in h.log[since:] if m.get_type() == "STATUSTEXT"]
    assert alarm[0].severity <= M.MAV_SEVERITY_CRITICAL
    return hb


def test_no_failsafe_while_heartbeats_come():
    h = InProc()
    start_link_loss(h)
    h.run(10)
    assert h.heartbeat().system_status == M.MAV_STATE_STANDBY
    assert not any("link lost" in t for t in h.texts())


def test_link_loss_in_air_returns_to_launch_and_lands():
    h = InProc(SimVehicle(domain=Domain.AIR, start_ne=(0, -8)))
    start_link_loss(h)
    arm(h)
    ack = h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert h.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2000, 20) is not None
    h.run(2)
    assert mode_of(h)[:2] == (AUTO, AUTO_LOITER)
    hb = lose_link(h)
    assert decode_mode(hb.custom_mode)[:3] == (AUTO, AUTO_RTL, Domain.AIR)
    assert any("returning" in t for t in h.texts())
    landed = h.wait("EXTENDED_SYS_STATE",
                    lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND, 90)
    assert landed is not None, "never landed after the return"
    h.run(1)
    pos = last(h, "GLOBAL_POSITION_INT")
    assert abs(pos.relative_alt) < 300
    local = last(h, "LOCAL_POSITION_NED")
    assert math.hypot(local.x, local.y) < 2.0  # back at the launch point
    assert h.heartbeat().system_status == M.MAV_STATE_CRITICAL


def test_link_loss_under_water_surfaces():
    h = InProc(SimVehicle(domain=Domain.UNDERWATER, start_ne=(0, 70), start_down=0.07))
    start_link_loss(h)
    arm(h)
    h.fw.vehicle.underwater.set_depth(1.0)
    assert h.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt < -900, 20) is not None
    h.run(2)
    assert last(h, "SCALED_PRESSURE").press_diff > 80  # ~1 m of water
    hb = lose_link(h)
    assert decode_mode(hb.custom_mode)[:3] == (AUTO, AUTO_RTL, Domain.UNDERWATER)
    assert any("surfacing" in t for t in h.texts())
    h.run(15)
    assert last(h, "GLOBAL_POSITION_INT").relative_alt > -150
    assert last(h, "SCALED_PRESSURE").press_diff < 15
    assert h.heartbeat().system_status == M.MAV_STATE_CRITICAL


@pytest.mark.parametrize(("domain", "start", "down", "far"), [
    (Domain.LAND, (0, 0), None, (0, -40)),
    (Domain.SURFACE, (0, 60), 0.02, (0, 100)),
], ids=["land", "surface"])
def test_link_loss_on_land_and_surface_stops_and_holds(domain, start, down, far):
    h = InProc(SimVehicle(domain=domain, start_ne=start, start_down=down))
    start_link_loss(h)
    assert h.upload(land_waypoints(h, [far])) == M.MAV_MISSION_ACCEPTED
    arm(h)
    assert h.command(SET_MODE, CUSTOM, AUTO, AUTO_MISSION).result == M.MAV_RESULT_ACCEPTED
    h.run(5)
    assert last(h, "VFR_HUD").groundspeed > 0.5, "not moving before the link loss"
    hb = lose_link(h)
    assert decode_mode(hb.custom_mode)[:3] == (AUTO, AUTO_LOITER, domain)
    assert any("holding" in t for t in h.texts())
    h.run(5)
    speeds = [m.groundspeed for m in h.log[-400:] if m.get_type() == "VFR_HUD"][-8:]
    assert max(speeds) < 0.15, speeds
    pos = [m for m in h.log if m.get_type() == "LOCAL_POSITION_NED"]
    assert math.hypot(pos[-1].x - pos[-10].x, pos[-1].y - pos[-10].y) < 0.2
    assert mode_of(h)[:2] == (AUTO, AUTO_LOITER)


def test_link_regained_clears_the_failsafe():
    h = InProc()
    start_link_loss(h)
    lose_link(h)
    since = len(h.log)
    h.heartbeats = True
    hb = h.wait("HEARTBEAT", lambda m: m.system_status != M.MAV_STATE_CRITICAL, 3)
    assert hb is not None and hb.system_status == M.MAV_STATE_STANDBY
    assert "GCS link regained" in h.texts(since)


# --------------------------------------------------------------------------- fuzz


def valid_corpus(h: InProc, rng: random.Random, size: int, acting: bool = True) -> bytes:
    """Valid frames of many kinds: the firmware's own telemetry and GCS messages (with
    `acting`, also PARAM_SET of NAV_ACC_RAD and arm/disarm)."""
    mav = gcs_mav()
    h.run(20)
    out = bytearray(h.raw)
    makers = [
        lambda: gcs_heartbeat(mav),
        lambda: mav.param_request_read_encode(1, 1, b"MPC_XY_CRUISE", -1),
        lambda: command_long(mav, M.MAV_CMD_REQUEST_MESSAGE, rng.choice([148, 435, 33, 0])),
        lambda: mav.mission_request_list_encode(1, 1, rng.choice([0, 1, 2])),
        lambda: mav.timesync_encode(0, rng.randrange(1 << 40)),
    ]
    if acting:
        makers += [lambda: param_set(mav, "NAV_ACC_RAD", rng.uniform(0.2, 20)),
                   lambda: command_long(mav, ARM, rng.choice([0, 1]))]
    while len(out) < size:
        m = rng.choice(makers)()
        out += m.pack(mav)
    return bytes(out[:size])


GUARD = bytes(280)  # longer than any frame: flushes a bogus header the garbage left behind


def test_fuzz_a_million_random_and_bit_flipped_bytes():
    rng = random.Random(20240601)
    h = InProc()
    corpus = bytearray(valid_corpus(h, rng, 500_000))
    for _ in range(5000):  # ~1 flip per 100 bytes
        i = rng.randrange(len(corpus))
        corpus[i] ^= 1 << rng.randrange(8)
    data = rng.randbytes(500_000) + bytes(corpus)
    t0 = time.monotonic()
    fed = 0
    while fed < len(data):
        n = min(rng.randint(1, 8192), len(data) - fed)
        h.send_bytes(data[fed:fed + n])
        fed += n
        if rng.random() < 0.1:
            h.fw.step()
            h.clock.advance(0.02)
            h.fw.take_output()
    h.fw.receive(GUARD)
    elapsed = time.monotonic() - t0
    assert len(data) == fed == 1_000_000
    assert elapsed < 90, f"{elapsed:.1f} s for a million bytes"  # not quadratic
    assert h.fw.rx_errors > 1000  # the garbage was seen and counted, never raised
    # still alive and answering
    h.fw.take_output()
    h.drain()
    assert h.get_param("NAV_ACC_RAD") > 0
    assert h.heartbeat() is not None


def test_fuzz_valid_frames_between_garbage_still_act():
    rng = random.Random(7)
    h = InProc()
    flipped = bytearray(valid_corpus(InProc(), rng, 100_000, acting=False))
    for _ in range(2000):
        i = rng.randrange(len(flipped))
        flipped[i] ^= 1 << rng.randrange(8)
    values, arm_frames = [], 0
    t0 = time.monotonic()
    for k in range(200):
        garbage = rng.randbytes(rng.randint(0, 3000)) if k % 2 else bytes(
            flipped[(s := rng.randrange(len(flipped) - 3000)):s + rng.randint(0, 3000)])
        h.send_bytes(garbage + GUARD)
        if k % 10 == 9:
            h.send(command_long(h.mav, ARM, 1, FORCE))
            arm_frames += 1
        else:
            value = round(rng.uniform(0.2, 20.0), 3)
            values.append(value)
            h.send(param_set(h.mav, "NAV_ACC_RAD", value))
        h.pump()
    assert time.monotonic() - t0 < 20
    echoes = [m.param_value for m in h.log
              if m.get_type() == "PARAM_VALUE" and m.param_id == "NAV_ACC_RAD"]
    assert echoes == pytest.approx(values, abs=1e-5)  # every one acted, in order
    acks = [m for m in h.log if m.get_type() == "COMMAND_ACK" and m.command == ARM]
    assert len(acks) == arm_frames and all(a.result == M.MAV_RESULT_ACCEPTED for a in acks)
    assert h.get_param("NAV_ACC_RAD") == pytest.approx(values[-1], abs=1e-5)
    assert h.fw.vehicle.armed


def random_message(cls, rng: random.Random, names: list[str]):
    """An instance of `cls` with random (also extreme) field values."""
    floats = [0.0, 1.0, -1.0, 0.5, 255.0, 1e30, -1e30, 1e10, math.nan, math.inf, -math.inf]
    commands = [CMD_SET_DOMAIN, ARM, SET_MODE, 262, 22, 21, 20, 300, 224, 193, 511, 512,
                520, 245, 0, 65535]
    args = []
    for name in cls.fieldnames:
        i = cls.ordered_fieldnames.index(name)
        ftype, alen = cls.fieldtypes[cls.fieldnames.index(name)], cls.array_lengths[i]

        def value(ftype=ftype, name=name):
            if ftype in ("float", "double"):
                return rng.choice(floats) if rng.random() < 0.3 else rng.uniform(-1e3, 1e3)
            bits = int("".join(c for c in ftype if c.isdigit()))
            lo, hi = ((-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if not ftype.startswith("u")
                      else (0, (1 << bits) - 1))
            if name == "target_system":
                return rng.choice([0, 1, 1, 1, 7])
            if name == "command":
                return rng.choice(commands)
            if name == "mission_type":
                return rng.choice([0, 1, 2, 3, 255])
            return rng.choice([lo, hi, 0, 1, rng.randint(lo, hi), rng.randint(0, 10)])

        if ftype == "char":
            if name == "param_id":
                args.append(rng.choice(names).encode())
            else:
                args.append(bytes(rng.randrange(32, 127) for _ in range(rng.randint(0, alen))))
        elif alen:
            args.append([value() for _ in range(alen)])
        else:
            args.append(value())
    return cls(*args)


def test_fuzz_every_message_type_with_random_fields():
    """Well-formed frames of every message the dialect knows, with random values (NaN and
    infinities too), stepping in between: nothing raises out of receive() or step()."""
    rng = random.Random(3)
    h = InProc()
    classes = [c for c in M.mavlink_map.values() if c.msgname != "SETUP_SIGNING"]
    packed = 0
    t0 = time.monotonic()
    for i in range(20000):
        cls = rng.choice(classes)
        try:
            frame = random_message(cls, rng, h.fw.store.names).pack(h.mav)
        except Exception:  # noqa: BLE001 - a value pymavlink cannot pack: not a frame
            continue
        packed += 1
        h.send_bytes(frame)
        if i % 20 == 0:
            h.pump()
    assert packed > 15000
    assert time.monotonic() - t0 < 30
    h.pump(50)
    assert h.fw.signing is None
    assert h.get_param("NAV_ACC_RAD") > 0
    # streams may have been switched off by random SET_MESSAGE_INTERVALs: ask for one
    ack = h.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert h.log[-1].get_type() == "HEARTBEAT"


# --------------------------------------------------------------------------- strict decoding


def test_every_frame_is_mavlink2_and_decodes_strictly():
    """30 s simulated with a GCS that requests every message and exercises commands, missions
    and parameters; every byte out is a MAVLink 2 frame of the development dialect."""
    h = InProc()
    h.heartbeats = True
    mav = h.mav
    for msg_id in sorted(M.mavlink_map):
        h.send(command_long(mav, M.MAV_CMD_REQUEST_MESSAGE, msg_id, 0))
        h.pump()
    h.send(command_long(mav, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1))
    for mtype in (0, 1, 2):
        items = waypoint_items(mav, 5, mission_type=mtype, seed=mtype)
        if mtype == 1:  # a fence: one inclusion polygon
            items = [mav.mission_item_int_encode(
                1, 1, i, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                0, 1, 4, 0, 0, 0, int((23.048 + dy) * 1e7), int((113.401 + dx) * 1e7), 0, 1)
                for i, (dy, dx) in enumerate([(-1e-3, -1e-3), (-1e-3, 1e-3), (1e-3, 1e-3),
                                              (1e-3, -1e-3)])]
        assert h.upload(items, mtype) == M.MAV_MISSION_ACCEPTED
        assert len(h.download(mtype)) == len(items)
        h.send(mav.mission_request_list_encode(1, 1, mtype))
        h.pump()
        h.send(mav.mission_request_encode(1, 1, 0, mtype))  # legacy: MISSION_ITEM answer
        h.pump()
    h.send(mav.mission_set_current_encode(1, 1, 2))
    h.send(mav.mission_set_current_encode(1, 1, 99))  # out of range: a STATUSTEXT
    h.send(mav.mission_clear_all_encode(1, 1, 1))
    h.send(mav.mission_count_encode(1, 1, 3, 7))  # unsupported type
    h.send(mav.param_request_list_encode(1, 1))
    h.send(mav.param_request_read_encode(1, 1, b"", 3))
    h.send(param_set(mav, "NAV_ACC_RAD", 99.0))  # out of range
    h.send(param_set(mav, "NO_SUCH_PARAM", 1.0))
    h.send(mav.timesync_encode(0, 12345))
    h.send(command_long(mav, M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20_000))
    h.send(command_long(mav, 65000))  # unknown command
    h.pump(10)
    h.send(command_long(mav, CMD_SET_DOMAIN, Domain.UNDERWATER))  # long STATUSTEXT, chunked
    arm(h)
    h.final_ack(CMD_SET_DOMAIN, Domain.AIR)
    h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    h.run(4)
    h.command(M.MAV_CMD_NAV_LAND)
    h.command(SET_MODE, CUSTOM, 2, 0)
    h.send(mav.set_mode_encode(1, CUSTOM, 4 << 16 | 3 << 24))
    elapsed = h.clock.t - 1000.0
    h.run(max(0.0, 30.0 - elapsed))
    assert h.clock.t - 1000.0 >= 29.99

    raw = frames(bytes(h.raw))
    assert len(raw) > 2000
    strict = M.MAVLink(None)
    strict.robust_parsing = False
    seqs = []
    types = set()
    for f in raw:
        msgs = strict.parse_buffer(f) or []
        assert len(msgs) == 1, f.hex()
        m = msgs[0]
        assert m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN"), m
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)
        assert f[2] == 0 and f[3] == 0  # no incompat/compat flags: unsigned, nothing exotic
        payload = f[10:10 + f[1]]
        assert f[1] >= 1 and (f[1] == 1 or payload[-1] != 0), "payload not truncated"
        seqs.append(f[4])
        types.add(m.get_type())
    assert strict.total_receive_errors == 0
    assert len(seqs) == len(raw)  # sequence numbers: test_sequence_numbers_advance
    expected = {"HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT", "COMMAND_ACK",
                "AUTOPILOT_VERSION", "AVAILABLE_MODES", "PARAM_VALUE", "MISSION_COUNT",
                "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_INT", "MISSION_ACK",
                "STATUSTEXT", "TIMESYNC", "EXTENDED_SYS_STATE", "HOME_POSITION",
                "CURRENT_MODE", "MISSION_CURRENT", "AVAILABLE_MODES_MONITOR"}
    assert expected <= types, expected - types
    # every REQUEST_MESSAGE got exactly one final answer
    acks = [m for m in h.log if m.get_type() == "COMMAND_ACK"
            and m.command == M.MAV_CMD_REQUEST_MESSAGE]
    assert len(acks) == len(M.mavlink_map)


def test_sequence_numbers_advance():
    """MAVLink seq goes up by one per frame (GCSs measure link loss from it)."""
    h = InProc()
    h.run(3)
    seqs = [f[4] for f in frames(bytes(h.raw))]
    assert len(seqs) > 100
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False))


# --------------------------------------------------------------------------- commands


def test_retried_command_gets_the_same_ack_without_running_again():
    h = InProc()  # on land: a take-off is refused, with a STATUSTEXT each time it runs
    first = h.command(M.MAV_CMD_NAV_TAKEOFF)
    assert first.result == M.MAV_RESULT_DENIED
    said = len(h.texts())
    for confirmation in (1, 2):
        again = h.command(M.MAV_CMD_NAV_TAKEOFF, confirmation=confirmation)
        assert again.result == first.result
    assert len(h.texts()) == said, "the retry ran the command again"
    # a new command (confirmation 0) runs again
    assert h.command(M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_DENIED
    assert len(h.texts()) == said + 1
    # an accepted one: the retry is ACCEPTED too, and the mode stays what the first set
    assert h.command(SET_MODE, CUSTOM, 1, 0).result == M.MAV_RESULT_ACCEPTED
    assert h.command(SET_MODE, CUSTOM, 1, 0, confirmation=1).result == M.MAV_RESULT_ACCEPTED
    assert mode_of(h)[:2] == (1, 0)
    # after ACK_MEMORY_S (3 s) a retry is a new command
    h.run(3.5)
    said = len(h.texts())
    assert h.command(M.MAV_CMD_NAV_TAKEOFF, confirmation=1).result == M.MAV_RESULT_DENIED
    assert len(h.texts()) == said + 1


def test_retried_request_message_sends_the_message_again():
    """A retried REQUEST_MESSAGE (confirmation>0) gets the ACK and the message again: they
    leave in one datagram, so a retry means both were lost."""
    h = InProc()
    ack = h.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert sum(m.get_type() == "AUTOPILOT_VERSION" for m in h.log) == 1
    # that answer was lost; the GCS retries
    h.send(command_long(h.mav, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                        confirmation=1))
    out = h.pump()
    assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
    assert any(m.get_type() == "AUTOPILOT_VERSION" for m in out)


def test_retried_domain_switch_in_progress_is_not_a_second_transition():
    h = InProc()
    h.send(command_long(h.mav, CMD_SET_DOMAIN, Domain.AIR))
    first = h.wait("COMMAND_ACK", lambda m: m.command == CMD_SET_DOMAIN, 0.5)
    assert first.result == M.MAV_RESULT_IN_PROGRESS
    h.run(1.0)
    _, _, domain, transition = mode_of(h)
    assert transition and domain == Domain.LAND  # bit 8 while the transition runs
    for confirmation in (1, 2, 3):
        h.send(command_long(h.mav, CMD_SET_DOMAIN, Domain.AIR, confirmation=confirmation))
        ack = h.wait("COMMAND_ACK", lambda m: m.command == CMD_SET_DOMAIN, 0.1)
        assert ack.result == M.MAV_RESULT_IN_PROGRESS
        assert 0 < ack.progress < 100
    acks = []
    h.run(20, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == CMD_SET_DOMAIN
          and acks.append(m) is None and m.result != M.MAV_RESULT_IN_PROGRESS)
    assert acks[-1].result == M.MAV_RESULT_ACCEPTED
    progress = [a.progress for a in acks if a.result == M.MAV_RESULT_IN_PROGRESS]
    assert progress == sorted(progress)
    texts = h.texts()
    assert texts.count("Transition to air started") == 1
    assert texts.count("Transition done: air") == 1
    assert mode_of(h)[2:] == (Domain.AIR, False)
    # the final answer is remembered for a late retry
    again = h.command(CMD_SET_DOMAIN, Domain.AIR, confirmation=4)
    assert again.result == M.MAV_RESULT_ACCEPTED


def test_forbidden_domain_switch_is_denied_with_a_reason():
    h = InProc()
    since = len(h.log)
    acks = h.final_ack(CMD_SET_DOMAIN, Domain.UNDERWATER)
    assert [a.result for a in acks] == [M.MAV_RESULT_DENIED]
    assert any("not in water" in t for t in h.texts(since)), h.texts(since)
    assert h.command(CMD_SET_DOMAIN, 7).result == M.MAV_RESULT_DENIED
    assert h.command(CMD_SET_DOMAIN, 1.5).result == M.MAV_RESULT_DENIED
    assert mode_of(h)[2:] == (Domain.LAND, False)


def count(msgs, mtype: str) -> int:
    return sum(m.get_type() == mtype for m in msgs)


def test_set_message_interval_changes_a_stream():
    h = InProc()
    assert 95 <= count(h.run(10), "ATTITUDE") <= 105  # default 10 Hz
    ack = h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert 495 <= count(h.run(10), "ATTITUDE") <= 505  # 50 Hz
    h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    h.run(0.1)
    assert count(h.run(10), "ATTITUDE") == 0
    assert count(h.log[-200:], "HEARTBEAT") > 0  # only that stream stopped
    h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0)  # default again
    assert 95 <= count(h.run(10), "ATTITUDE") <= 105
    h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, 1_000_000)
    assert 9 <= count(h.run(10), "GPS_RAW_INT") <= 11
    unknown = h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 60000, 1000)
    assert unknown.result == M.MAV_RESULT_UNSUPPORTED


def test_set_mode_to_a_mode_missing_in_the_domain_is_denied():
    h = InProc()
    before = mode_of(h)
    for main, sub in ((2, 0), (3, 0), (AUTO, 2), (AUTO, 6), (9, 0)):  # no such land modes
        since = len(h.log)
        ack = h.command(SET_MODE, CUSTOM, main, sub)
        assert ack.result == M.MAV_RESULT_DENIED, (main, sub)
        assert any("does not exist" in t for t in h.texts(since))
    assert mode_of(h) == before
    assert h.command(SET_MODE, 0, 1, 0).result == M.MAV_RESULT_DENIED  # not a custom mode
    assert h.command(SET_MODE, CUSTOM, 1, 0).result == M.MAV_RESULT_ACCEPTED  # Land Manual
    assert mode_of(h)[:2] == (1, 0)
    std = h.command(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_TAKEOFF)
    assert std.result == M.MAV_RESULT_DENIED


def test_disarm_while_flying_needs_force():
    h = InProc(SimVehicle(domain=Domain.AIR, start_ne=(0, -8)))
    arm(h)
    h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert h.wait("EXTENDED_SYS_STATE",
                  lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20) is not None
    since = len(h.log)
    assert h.command(ARM, 0).result == M.MAV_RESULT_DENIED
    assert any("flying" in t for t in h.texts(since))
    assert h.fw.vehicle.armed
    assert h.heartbeat().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert h.command(ARM, 0, FORCE).result == M.MAV_RESULT_ACCEPTED
    assert not h.fw.vehicle.armed
    assert not h.heartbeat().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


# The MAVLink command protocol answers every COMMAND_LONG with a final COMMAND_ACK. MAVSDK
# sends NaN for every parameter it does not set when the autopilot is not ArduPilot
# (MavlinkCommandSender::maybe_reserved), e.g. param2 of its arm() and disarm().
NAN_CASES = {
    "arm, param2 NaN (MAVSDK arm)": (ARM, (1.0, math.nan), M.MAV_RESULT_ACCEPTED),
    "disarm, param2 NaN (MAVSDK disarm)": (ARM, (0.0, math.nan), M.MAV_RESULT_ACCEPTED),
    "arm, param2 inf": (ARM, (1.0, math.inf), M.MAV_RESULT_ACCEPTED),
    "set mode, sub NaN": (SET_MODE, (CUSTOM, 1, math.nan), M.MAV_RESULT_ACCEPTED),
    "request message, id NaN": (M.MAV_CMD_REQUEST_MESSAGE, (math.nan,), None),
    "available modes, index NaN": (M.MAV_CMD_REQUEST_MESSAGE, (435, math.nan), None),
    "message interval, inf": (M.MAV_CMD_SET_MESSAGE_INTERVAL, (30, math.inf), None),
    "mission start, first item inf": (M.MAV_CMD_MISSION_START, (math.inf,), None),
    "take-off, all NaN (MAVSDK takeoff)": (M.MAV_CMD_NAV_TAKEOFF, (math.nan,) * 7, None),
}


@pytest.mark.parametrize("case", list(NAN_CASES))
def test_every_command_with_non_finite_params_is_answered(case):
    command, params, expected = NAN_CASES[case]
    h = InProc()
    errors = h.fw.rx_errors
    ack = h.command(command, *params)
    assert ack is not None, f"{case}: no COMMAND_ACK"
    assert ack.result != M.MAV_RESULT_IN_PROGRESS
    if expected is not None:
        assert ack.result == expected
    assert h.fw.rx_errors == errors, "a handler raised"


def test_domain_switch_without_a_target_is_denied():
    """param1 NaN (the target not given) is DENIED, not read as 0 = AIR."""
    h = InProc()
    since = len(h.log)
    ack = h.command(CMD_SET_DOMAIN, math.nan)
    assert ack.result == M.MAV_RESULT_DENIED
    assert any("unknown domain" in t for t in h.texts(since)), h.texts(since)
    h.run(1)
    assert not h.fw.vehicle.transitioning
    assert mode_of(h)[2:] == (Domain.LAND, False)


# --------------------------------------------------------------------------- missions


def test_failed_upload_keeps_the_old_mission():
    h = InProc()
    a = waypoint_items(h.mav, 4, seed=1)
    b = waypoint_items(h.mav, 6, seed=2)
    assert h.upload(a) == M.MAV_MISSION_ACCEPTED
    keys = [item_key(m) for m in a]
    # B: MISSION_COUNT, then silence; the server retries, then cancels
    h.send(h.mav.mission_count_encode(1, 1, len(b), 0))
    out = h.run(20, until=lambda m: m.get_type() == "MISSION_ACK")
    requests = [m for m in out if m.get_type() == "MISSION_REQUEST_INT"]
    assert len(requests) >= 3 and all(m.seq == 0 for m in requests)
    assert out[-1].get_type() == "MISSION_ACK"
    assert out[-1].type == M.MAV_MISSION_OPERATION_CANCELLED
    assert [item_key(m) for m in h.download()] == keys
    # B again: three items answered, then silence
    h.send(h.mav.mission_count_encode(1, 1, len(b), 0))
    answered = 0
    out = []
    for _ in range(1000):
        got = h.pump()
        out += got
        for m in got:
            if m.get_type() == "MISSION_REQUEST_INT" and answered < 3 and m.seq == answered:
                h.send(b[m.seq])
                answered += 1
        if any(m.get_type() == "MISSION_ACK" for m in got):
            break
    assert answered == 3
    assert out[-1].get_type() == "MISSION_ACK"
    assert out[-1].type == M.MAV_MISSION_OPERATION_CANCELLED
    assert [item_key(m) for m in h.download()] == keys
    # B cancelled by the GCS itself: no answer, A stays
    h.send(h.mav.mission_count_encode(1, 1, len(b), 0))
    h.pump()
    h.send(h.mav.mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0))
    out = h.run(10)
    assert not [m for m in out if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")]
    assert [item_key(m) for m in h.download()] == keys
    # and a complete upload replaces it
    assert h.upload(b) == M.MAV_MISSION_ACCEPTED
    assert [item_key(m) for m in h.download()] == [item_key(m) for m in b]


def test_mission_on_land_reports_current_and_reached_items():
    h = InProc()
    h.heartbeats = True
    hn, he, _ = h.fw.commander.home_ned
    points = [(hn + 5, he), (hn + 10, he), (hn + 10, he - 5)]
    items = land_waypoints(h, points)
    assert h.upload(items) == M.MAV_MISSION_ACCEPTED
    assert h.wait("MISSION_CURRENT", seconds=2).mission_state == M.MISSION_STATE_NOT_STARTED
    arm(h)
    assert h.command(SET_MODE, CUSTOM, AUTO, AUTO_MISSION).result == M.MAV_RESULT_ACCEPTED
    since = len(h.log)
    reached = []
    h.run(90, until=lambda m: m.get_type() == "MISSION_ITEM_REACHED"
          and reached.append(m.seq) is None and m.seq == len(items) - 1)
    assert reached == [0, 1, 2]
    h.run(2)
    current = [m for m in h.log[since:] if m.get_type() == "MISSION_CURRENT"]
    seqs = [m.seq for m in current]
    assert seqs == sorted(seqs) and {0, 1, 2} <= set(seqs)
    assert all(m.total == len(items) for m in current)
    assert any(m.mission_state == M.MISSION_STATE_ACTIVE for m in current)
    assert current[-1].mission_state == M.MISSION_STATE_COMPLETE
    assert "Mission finished" in h.texts(since)
    local = last(h, "LOCAL_POSITION_NED")
    assert math.hypot(local.x - points[-1][0], local.y - points[-1][1]) < 1.5
    main, sub, domain, _ = mode_of(h)
    assert domain == Domain.LAND


def test_parameters_persist_in_the_params_file(tmp_path):
    path = tmp_path / "vehicle.params"
    h = InProc(params_path=path)
    assert h.set_param("NAV_ACC_RAD", 7.0) == 7.0
    assert h.set_param("COM_DL_LOSS_T", 33.0) == 33.0
    assert path.exists()
    assert "NAV_ACC_RAD\t7.0" in path.read_text()
    again = InProc(params_path=path)
    assert again.get_param("NAV_ACC_RAD") == 7.0
    assert again.get_param("COM_DL_LOSS_T") == 33.0
    assert again.get_param("MPC_XY_CRUISE") == InProc().get_param("MPC_XY_CRUISE")
    # a rejected value is not written
    assert again.set_param("NAV_ACC_RAD", 999.0) == 7.0
    assert InProc(params_path=path).get_param("NAV_ACC_RAD") == 7.0


def test_param_set_answers_with_the_value_and_request_list_is_complete():
    h = InProc()
    h.send(h.mav.param_request_list_encode(1, 1))
    values = [m for m in h.pump() if m.get_type() == "PARAM_VALUE"]
    n = values[0].param_count
    assert sorted(m.param_index for m in values) == list(range(n))
    assert all(m.param_count == n for m in values)
    ints = [m for m in values if m.param_type == M.MAV_PARAM_TYPE_INT32]
    assert all(m.param_value == int(m.param_value) for m in ints)  # C-cast: the float value
    by_index = {m.param_index: m.param_id for m in values}
    h.send(h.mav.param_request_read_encode(1, 1, b"", 5))
    assert h.wait("PARAM_VALUE").param_id == by_index[5]
    h.send(h.mav.param_request_read_encode(1, 1, b"", n))  # out of range: silence
    assert h.wait("PARAM_VALUE", seconds=0.5) is None


def test_chunked_statustext_is_reassembled():
    h = InProc()
    h.command(CMD_SET_DOMAIN, Domain.UNDERWATER)
    chunks = [m for m in h.log if m.get_type() == "STATUSTEXT" and m.id != 0]
    assert len(chunks) >= 2 and len({m.id for m in chunks}) == 1
    assert [m.chunk_seq for m in chunks] == list(range(len(chunks)))
    text = statustexts(h.log)[-1]
    assert text.startswith("Domain switch denied") and text.endswith("not in water")


# --------------------------------------------------------------------------- items the navigator
# cannot execute: refused at upload (these used to raise out of Firmware.step() and stop serve)


def nan_domain_item(h: InProc, seq: int):
    return h.mav.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_MISSION, CMD_SET_DOMAIN, 0, 1,
                                         math.nan, 0, 0, 0, 0, 0, 0.0, 0)


@pytest.mark.parametrize(("bad", "result"), [
    ("domain param1 NaN", M.MAV_MISSION_INVALID_PARAM1),
    ("domain param1 7", M.MAV_MISSION_INVALID_PARAM1),
    ("waypoint z NaN", M.MAV_MISSION_INVALID_PARAM7),
    ("loiter time NaN", M.MAV_MISSION_INVALID_PARAM1),
])
def test_items_the_navigator_cannot_run_are_refused_at_upload(bad, result):
    h = InProc()
    hn, he, _ = h.fw.commander.home_ned
    good = land_waypoints(h, [(hn + 3, he), (hn + 6, he)])
    assert h.upload(good) == M.MAV_MISSION_ACCEPTED
    items = land_waypoints(h, [(hn + 3, he), (hn + 6, he)])
    if bad == "domain param1 NaN":
        items[1] = nan_domain_item(h, 1)
    elif bad == "domain param1 7":
        items[1] = nan_domain_item(h, 1)
        items[1].param1 = 7.0
    elif bad == "waypoint z NaN":
        items[1].z = math.nan
    else:
        items[1].command = M.MAV_CMD_NAV_LOITER_TIME
        items[1].param1 = math.nan
    assert h.upload(items) == result
    assert [item_key(m) for m in h.download()] == [item_key(m) for m in good]
    # the old mission still runs, and the firmware keeps stepping
    arm(h)
    assert h.command(SET_MODE, CUSTOM, AUTO, AUTO_MISSION).result == M.MAV_RESULT_ACCEPTED
    reached = h.wait("MISSION_ITEM_REACHED", lambda m: m.seq == 1, 60)
    assert reached is not None
    assert all(math.isfinite(v) for v in h.fw.truth().values())


def test_heartbeat_of_another_gcs_type_does_not_feed_the_link_timer():
    h = InProc()
    start_link_loss(h)
    h.heartbeats = False
    other = M.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    for _ in range(6):  # an onboard computer's heartbeat is not the GCS link
        h.send_bytes(other.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER,
                                            M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(other))
        h.run(1)
    assert h.heartbeat().system_status == M.MAV_STATE_CRITICAL


def test_firmware_sysid_and_targeting():
    fw = Firmware(sysid=7, link_clock=lambda: 0.0)
    mav = gcs_mav()
    fw.receive(param_set(mav, "NAV_ACC_RAD", 3.0, target=(1, 1)).pack(mav))  # not us
    fw.receive(param_set(mav, "MPC_XY_CRUISE", 3.0, target=(7, 1)).pack(mav))
    fw.step()
    msgs = M.MAVLink(None).parse_buffer(fw.take_output())
    values = {m.param_id: m.param_value for m in msgs if m.get_type() == "PARAM_VALUE"}
    assert values == {"MPC_XY_CRUISE": 3.0}
    assert all(m.get_srcSystem() == 7 for m in msgs)
