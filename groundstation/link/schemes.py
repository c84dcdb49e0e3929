"""Link URL schemes: the built-in transports (UDP, TCP, serial) and the plug-ins.

A plug-in scheme (`sim://`, `replay:`) is a transport class or factory registered under its
name, by `register_scheme` or through the `wukong_gcs.link_schemes` entry points of the
installed packages (pyproject.toml). The core imports no plug-in, so it runs on a field laptop
that only talks to the real vehicle; a plug-in that cannot load is a clear error when its
URL is used.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from importlib.metadata import entry_points

from groundstation.link.transport_base import (
    DataCallback,
    LinkUrl,
    LinkUrlError,
    LostCallback,
    Transport,
)
from groundstation.link.transports import make_builtin_transport, parse_builtin_url

ENTRY_POINT_GROUP = "wukong_gcs.link_schemes"
TransportFactory = Callable[..., Transport]  # (LinkUrl, on_data, on_lost, **options)

_registered: dict[str, TransportFactory] = {}


def register_scheme(name: str, factory: TransportFactory) -> None:
    """Serve `name:` URLs with `factory(url, on_data, on_lost, **options)`."""
    _registered[name] = factory


@cache
def _entry_points() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def plugin_schemes() -> tuple[str, ...]:
    return tuple(sorted(set(_registered) | set(_entry_points())))


def _factory(name: str, url: str) -> TransportFactory:
    if name not in _registered:
        ep = _entry_points()[name]
        try:
            _registered[name] = ep.load()  # type: ignore[attr-defined]
        except ImportError as exc:  # the plug-in's package is not installed here
            raise LinkUrlError(f"{url}: the {name}: link is not available here ({exc})") \
                from None
    return _registered[name]


def parse_link_url(url: str) -> LinkUrl:
    """A built-in connection string (pymavlink's and MAVProxy's), or `SCHEME:...` of a
    plug-in (sim://, replay:FILE)."""
    scheme, sep, _ = url.partition(":")
    if sep and scheme in plugin_schemes():
        return LinkUrl(scheme, raw=url)
    return parse_builtin_url(url, plugin_schemes())


def make_transport(url: str, on_data: DataCallback, on_lost: LostCallback,
                   **options) -> Transport:
    parsed = parse_link_url(url)
    if parsed.kind not in plugin_schemes():
        return make_builtin_transport(parsed, on_data, on_lost)
    return _factory(parsed.kind, url)(parsed, on_data, on_lost, **options)
