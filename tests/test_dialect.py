"""The dialect: the checked-in module is what mavgen makes of wukong.xml, it speaks the same
wire as pymavlink's development dialect, and pymavlink's own tools load it."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import development

from groundstation.dialect import (
    CMD_SET_DOMAIN,
    TRANSITION_BIT,
    Domain,
    StatusTextAssembler,
    decode_custom_mode,
    encode_custom_mode,
    mavlink,
)
from groundstation.dialect._generate import MODULE, generate
from groundstation.dialect.install import install


def test_checked_in_module_is_what_mavgen_makes(tmp_path: Path) -> None:
    out = tmp_path / "wukong.py"
    generate(out)
    assert out.read_bytes() == MODULE.read_bytes(), (
        "groundstation/dialect/wukong.py differs from wukong.xml: run "
        "python -m groundstation.dialect._generate")


def test_same_wire_as_development() -> None:
    ours = {i: (c.msgname, c.crc_extra) for i, c in mavlink.mavlink_map.items()}
    theirs = {i: (c.msgname, c.crc_extra) for i, c in development.mavlink_map.items()}
    assert ours == theirs
    a = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    b = development.MAVLink(None, srcSystem=1, srcComponent=1)
    assert (a.heartbeat_encode(2, 12, 1, 0x0403_0001, 4).pack(a)
            == b.heartbeat_encode(2, 12, 1, 0x0403_0001, 4).pack(b))


def test_domain_command_and_codes_come_from_the_xml() -> None:
    assert mavlink.enums["WUKONG_CMD"][CMD_SET_DOMAIN].name == "WUKONG_CMD_SET_DOMAIN"
    assert mavlink.enums["WUKONG_CMD"][CMD_SET_DOMAIN].param[1] == "Target domain."
    names = {e.name for e in mavlink.enums["WUKONG_DOMAIN"].values()} - {"WUKONG_DOMAIN_ENUM_END"}
    assert names == {f"WUKONG_DOMAIN_{d.name}" for d in Domain}
    for d in Domain:
        assert getattr(mavlink, f"WUKONG_DOMAIN_{d.name}") == d.code
        assert Domain.from_code(d.code) is d
        assert Domain.parse(d.value.upper()) is d
    with pytest.raises(ValueError, match="unknown domain code 7 .0 air, 1 land"):
        Domain.from_code(7)
    with pytest.raises(ValueError, match="unknown domain 'sea'"):
        Domain.parse("sea")


def test_custom_mode_layout() -> None:
    cm = encode_custom_mode(mavlink.WUKONG_PX4_MAIN_MODE_AUTO, mavlink.WUKONG_PX4_AUTO_MODE_MISSION,
                            Domain.SURFACE, True)
    assert cm == (4 << 16) | (4 << 24) | TRANSITION_BIT | 3
    mode = decode_custom_mode(cm)
    assert (mode.main, mode.sub, mode.domain, mode.transition) == (4, 4, Domain.SURFACE, True)
    assert decode_custom_mode(0x00030000 | 9).domain is None  # a code this dialect lacks


def test_statustext_chunks_reassemble_in_any_order() -> None:
    text = "x" * 50 + "y" * 50 + "end"
    chunks = [text[i:i + 50] for i in range(0, len(text), 50)]
    asm = StatusTextAssembler()
    assert asm.add("a", chunks[1], 7, 1) is None
    assert asm.add("b", "short", 7, 0) == "short"  # another sender, same id
    assert asm.add("a", chunks[0], 7, 0) is None
    assert asm.add("a", chunks[2], 7, 2) == text
    assert asm.add("a", b"plain\x00\x00") == "plain"
    small = StatusTextAssembler(max_pending=2)
    for i in range(5):
        small.add("s", "z" * 50, i + 1)
    assert len(small.pending()) == 2


def test_mavlogdump_loads_the_dialect(tmp_path: Path) -> None:
    """`wukong-gcs dialect install`, then pymavlink's mavlogdump with --dialect wukong."""
    install()
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.command_long_encode(1, 1, CMD_SET_DOMAIN, 0, Domain.UNDERWATER.code,
                                    0, 0, 0, 0, 0, 0).pack(mav)
    log = tmp_path / "switch.tlog"
    log.write_bytes(struct.pack(">Q", 1_700_000_000_000_000) + frame)
    mavlogdump = Path(sys.executable).parent / "mavlogdump.py"
    probe = ("from pymavlink import mavutil; mavutil.set_dialect('wukong'); "
             "print(mavutil.mavlink.__name__, "
             f"mavutil.mavlink.enums['WUKONG_CMD'][{CMD_SET_DOMAIN}].name)")
    env = {**os.environ, "MAVLINK20": "1"}
    loaded = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                            text=True, check=True).stdout.split()
    assert loaded == ["pymavlink.dialects.v20.wukong", "WUKONG_CMD_SET_DOMAIN"]
    out = subprocess.run([sys.executable, str(mavlogdump), "--dialect", "wukong", "--verbose",
                          str(log)], env=env, capture_output=True, text=True, check=True).stdout
    assert f"command: {CMD_SET_DOMAIN} (MAV_CMD_USER_1)" in out  # common.xml's name for the id
    assert "param1: 2.0" in out
