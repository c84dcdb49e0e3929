"""Make the Wukong dialect loadable by pymavlink's own tools (mavlogdump, MAVProxy, mavutil).

pymavlink finds a dialect by module name in its `dialects/v20` (MAVLINK20=1) and
`dialects/v10` folders (`mavutil.set_dialect`, `--dialect wukong`, `MAVLINK_DIALECT=wukong`).
This copies `wukong.xml` into both, and the generated module into `v20`; for MAVLink 1
pymavlink builds its module from the XML on first use.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from groundstation.dialect._generate import MODULE, XML, pymavlink_xml_dir


def install(v20_dir: Path | None = None) -> list[Path]:
    """Copy the dialect into pymavlink's dialect folders; returns the files written."""
    v20 = v20_dir if v20_dir is not None else pymavlink_xml_dir()
    v10 = v20.parent / "v10"
    written = [Path(shutil.copy(XML, v20 / XML.name)), Path(shutil.copy(MODULE, v20 / MODULE.name))]
    if v10.is_dir():
        written.append(Path(shutil.copy(XML, v10 / XML.name)))
    return written
