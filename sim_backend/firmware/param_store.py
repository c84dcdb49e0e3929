"""The firmware's parameter store: the declared parameters, served over MAVLink, kept in a file.

Values travel as PARAM_VALUE with MAV_PARAM_TYPE_REAL32, integer parameters included (their
value is exact in a float), which is what PARAM_ENCODE_C_CAST means for every GCS. The file
format is QGroundControl's .params text (one line per parameter: vehicle id, component id,
name, value, type), so a QGC export loads too.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

from groundstation.dialect import mavlink
from sim_backend.params import PARAM_DECLS, PARAMS_BY_NAME, ParamSet

_INT_TYPES = (mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT8,
              mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT16,
              mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32)


class ParamFileError(ValueError):
    pass


class ParamStore:
    def __init__(self, params: ParamSet, path: Path | None = None,
                 on_change: Callable[[str, float], None] | None = None) -> None:
        self.params = params
        self.names = [d.name for d in PARAM_DECLS]
        self.index = {n: i for i, n in enumerate(self.names)}
        self.path = path
        self.on_change = on_change
        if path is not None and path.exists():
            for name, value in load_params_file(path).items():
                self.params.set(name, value)

    def param_type(self, name: str) -> int:
        # Every value travels as REAL32, integers included: GCSs disagree on how an INT32 is
        # packed into the float (MAVSDK assumes PX4's byte-wise copy whatever the autopilot
        # announces), and a REAL32 holding 50.0 reads the same in all of them.
        return mavlink.MAV_PARAM_TYPE_REAL32

    @staticmethod
    def decode_set(value: float, param_type: int) -> float:
        """The value a PARAM_SET means: a byte-wise packed integer (PX4's encoding, used by
        MAVSDK) shows up as a tiny denormal float; C-cast and REAL32 values are as they are."""
        if param_type in _INT_TYPES and value != 0.0 and abs(value) < 1e-30:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return value

    def value_msg(self, mav: mavlink.MAVLink, name: str) -> mavlink.MAVLink_param_value_message:
        return mav.param_value_encode(name.encode(), float(self.params[name]),
                                      self.param_type(name), len(self.names), self.index[name])

    def set(self, name: str, value: float) -> float:
        """Set with the declared range check; raises KeyError/ValueError with the reason."""
        new = self.params.set(name, value)
        if self.path is not None:
            save_params_file(self.path, self.params)
        if self.on_change is not None:
            self.on_change(name, new)
        return new


def save_params_file(path: Path, params: ParamSet, sysid: int = 1, compid: int = 1) -> None:
    lines = ["# Onboard parameters for Vehicle 1", "#", "# Vehicle-Id Component-Id Name Value Type"]
    for decl in PARAM_DECLS:
        ptype = 6 if decl.is_int else 9
        value = params[decl.name]
        text = str(int(value)) if decl.is_int else repr(float(value))
        lines.append(f"{sysid}\t{compid}\t{decl.name}\t{text}\t{ptype}")
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)  # atomic: a killed process leaves the old or the new file, never half


def load_params_file(path: Path) -> dict[str, float]:
    """Parse a QGC .params file; errors name the file and line."""
    out: dict[str, float] = {}
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) < 4:
            raise ParamFileError(f"{path}:{lineno}: expected 'sysid compid NAME VALUE [TYPE]'")
        name, text = fields[2], fields[3]
        try:
            value = float(text)
        except ValueError:
            raise ParamFileError(f"{path}:{lineno}: {name}: value {text!r} is not a number"
                                 ) from None
        if name not in PARAMS_BY_NAME:
            raise ParamFileError(f"{path}:{lineno}: unknown parameter {name!r}")
        try:
            out[name] = PARAMS_BY_NAME[name].check(value)
        except ValueError as exc:
            raise ParamFileError(f"{path}:{lineno}: {exc}") from None
    return out
