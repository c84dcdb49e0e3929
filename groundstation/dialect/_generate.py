"""Compile `wukong.xml` into `wukong.py` with pymavlink's own generator (mavgen).

The dialect includes `development.xml`; the included files are taken from the installed
pymavlink (pinned in pyproject.toml), so the checked-in module is what that pymavlink's mavgen
makes. `python -m groundstation.dialect._generate` rewrites it; tests/test_dialect.py fails
when the checked-in module differs from a fresh build.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import sys
import tempfile
from pathlib import Path

import pymavlink
from pymavlink.generator import mavgen, mavparse

HERE = Path(__file__).resolve().parent
XML = HERE / "wukong.xml"
MODULE = HERE / "wukong.py"
INCLUDED = ("development.xml", "common.xml", "standard.xml", "minimal.xml")


def pymavlink_xml_dir() -> Path:
    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def generate(out: Path) -> None:
    """Write the generated module to `out`; raises RuntimeError with mavgen's words."""
    with tempfile.TemporaryDirectory() as tmp:
        for name in INCLUDED:
            shutil.copy(pymavlink_xml_dir() / name, Path(tmp) / name)
        shutil.copy(XML, Path(tmp) / XML.name)
        opts = mavgen.Opts(str(Path(tmp) / "wukong.py"), wire_protocol=mavparse.PROTOCOL_2_0,
                           language="Python3", validate=True)
        said = io.StringIO()
        with contextlib.chdir(tmp), contextlib.redirect_stdout(said):
            ok = mavgen.mavgen(opts, [XML.name])
        if not ok:
            raise RuntimeError(f"mavgen failed on {XML}:\n{said.getvalue()}")
        shutil.copy(Path(tmp) / "wukong.py", out)


if __name__ == "__main__":
    generate(MODULE)
    print(f"wrote {MODULE}", file=sys.stderr)
