"""MAVLink 2 signing as both ends of a Wukong link agree on it: the key file format, the key
from a passphrase (as MAVProxy derives it) and the signing timestamp's clock."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

EPOCH_2015 = 1420070400  # signing timestamps count 10 us units from 2015-01-01


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key as MAVProxy derives it: sha256 of the passphrase."""
    return hashlib.sha256(passphrase.encode()).digest()


def load_key(path: Path) -> bytes:
    """A key file holds 32 raw bytes, 64 hex digits, or a passphrase on one line."""
    data = path.read_bytes()
    if len(data) == 32:
        return data
    text = data.decode(errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError(f"{path}: empty signing key file")
    return key_from_passphrase(text)


def signing_timestamp(unix_s: float) -> int:
    """The MAVLink signing timestamp for a Unix time."""
    return int((unix_s - EPOCH_2015) * 100_000)


def sign_outgoing(mav: Any, key: bytes, unix_s: float) -> None:
    """Make a pymavlink `MAVLink` object sign what it packs with `key` (link id 0), its
    timestamp starting at the Unix time `unix_s`."""
    signing = mav.signing
    signing.secret_key = key
    signing.link_id = 0
    signing.timestamp = signing_timestamp(unix_s)
    signing.sign_outgoing = True
