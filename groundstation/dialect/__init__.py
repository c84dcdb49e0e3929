"""The Wukong firmware's MAVLink contract, in one place.

- `wukong.xml`: the dialect (includes development.xml), the source of truth;
- `wukong`: the module pymavlink's mavgen makes from it (generated; do not edit);
- `domain`: the Domain type, the custom_mode layout, the forced-switch value and the
  interlock rule; `statustext`: STATUSTEXT chunk reassembly.

This package imports nothing else of the project (an import-linter contract checks it).
"""

from groundstation.dialect import wukong as mavlink
from groundstation.dialect.domain import (
    CMD_SET_DOMAIN,
    FORCE_MAGIC,
    TRANSITION_BIT,
    CustomMode,
    Domain,
    SwitchFacts,
    decode_custom_mode,
    encode_custom_mode,
    switch_refusal,
)
from groundstation.dialect.statustext import StatusTextAssembler

__all__ = ["CMD_SET_DOMAIN", "FORCE_MAGIC", "TRANSITION_BIT", "CustomMode", "Domain",
           "StatusTextAssembler", "SwitchFacts", "decode_custom_mode", "encode_custom_mode",
           "mavlink", "switch_refusal"]
