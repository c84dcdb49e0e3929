"""The mission panel's model: a Plan as table rows, and the edits the operator makes.

Items are typed as text the operator can read and write in one line, positions in local
metres east/north of the plan's home (or the world's origin):
    wp e=40 n=0 alt=5 hold=2        takeoff alt=5        land  (or: land e=60 n=0)
    domain air                      hold 10              return
    speed 1.5                       jump to=2 repeat=1   wp e=60 n=0 depth=1.2
Edits keep DO_JUMP targets pointing at the same items when items move, are inserted or
deleted. No textual here: unit-tested on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from groundstation.dialect import Domain
from groundstation.protocols.commands import command_name
from missions.model import (
    ChangeSpeed,
    Hold,
    Jump,
    Land,
    Plan,
    RawItem,
    ReturnHome,
    SetDomain,
    Takeoff,
    Waypoint,
    geodetic_to_local,
    leg_domains,
    local_to_geodetic,
    position_of,
)

KINDS = {"wp": Waypoint, "waypoint": Waypoint, "takeoff": Takeoff, "land": Land,
         "hold": Hold, "return": ReturnHome, "rtl": ReturnHome, "speed": ChangeSpeed,
         "jump": Jump, "domain": SetDomain}
SHORT = {Waypoint: "wp", Takeoff: "takeoff", Land: "land", Hold: "hold", ReturnHome: "return",
         ChangeSpeed: "speed", Jump: "jump", SetDomain: "domain"}
# The first bare value of each kind ("hold 10", "domain air", "speed 1.5").
BARE = {Hold: "seconds", SetDomain: "target", ChangeSpeed: "speed", Takeoff: "alt"}
ALIASES = {"alt": "alt_m", "hold": "hold_s", "seconds": "seconds", "speed": "speed_mps",
           "to": "target", "target": "target", "repeat": "repeat", "acceptance": "acceptance_m",
           "radius": "radius_m", "name": "name", "leg": "domain"}
DOMAIN_NAMES = ", ".join(Domain)  # "air, land, underwater, surface"


class EditError(ValueError):
    """What the operator typed cannot make an item; the message says which word and why."""


@dataclass(frozen=True)
class Row:
    index: int
    command: str
    domain: str
    position: str
    height: str
    issue: str = ""


def _tidy(value: float) -> float:
    """No '-0.0' in the table for a rounding error of a point on an axis."""
    return 0.0 if abs(value) < 0.05 else value


def _fmt(value: float) -> str:
    if not math.isfinite(value):
        return "nan"
    text = f"{value:.2f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


class PlanEditor:
    def __init__(self, plan: Plan | None = None, world=None) -> None:
        self.plan = plan if plan is not None else Plan()
        self.world = world
        self.issues: dict[int, list[str]] = {}
        self.dirty = False

    # ------------------------------------------------------------------ geometry
    @property
    def ref(self):
        if self.plan.home is not None:
            return self.plan.home
        if self.world is not None:
            return self.world
        return (23.0480, 113.4010, 0.0)  # the lake's origin, when no world map is loaded

    def local(self, lat: float, lon: float) -> tuple[float, float]:
        return geodetic_to_local(lat, lon, self.ref)

    def geodetic(self, east: float, north: float) -> tuple[float, float]:
        return local_to_geodetic(east, north, self.ref)

    def positions(self) -> list[tuple[int, float, float]]:
        """(index, east, north) of the items with a position, for the map."""
        out = []
        for i, item in enumerate(self.plan.items):
            pos = position_of(item)
            if pos is not None:
                out.append((i, *self.local(pos[0], pos[1])))
        return out

    # ------------------------------------------------------------------ rows
    def rows(self, start: Domain | None = None) -> list[Row]:
        items = self.plan.items
        try:
            domains = [str(d) for d in leg_domains(self.plan, Domain(start or Domain.LAND),
                                                   self.world)]
        except (ValueError, TypeError):
            domains = ["?"] * len(items)
        rows = []
        for i, item in enumerate(items):
            pos = position_of(item)
            if pos is None:
                where, height = "", ""
            else:
                e, n = self.local(pos[0], pos[1])
                where = f"{_tidy(e):.1f}, {_tidy(n):.1f}"
                depth = item.depth_m
                height = (f"d {depth:.1f} m" if depth is not None
                          else "" if math.isnan(pos[2]) else f"{pos[2]:.1f} m")
            rows.append(Row(i, self.describe(item), domains[i], where, height,
                            "; ".join(self.issues.get(i, []))))
        return rows

    @staticmethod
    def describe(item) -> str:
        if isinstance(item, SetDomain):
            return f"domain {item.target}"
        if isinstance(item, Hold):
            return f"hold {_fmt(item.seconds)} s"
        if isinstance(item, ChangeSpeed):
            return f"speed {_fmt(item.speed_mps)} m/s"
        if isinstance(item, Jump):
            return f"jump to {item.target} x{item.repeat}"
        if isinstance(item, RawItem):
            return command_name(item.command).removeprefix("MAV_CMD_").lower()
        return SHORT[type(item)]

    def set_issues(self, errors, warnings=()) -> None:
        """Validation issues onto their items (Issue.item None: the whole plan, index -1)."""
        self.issues = {}
        for kind, issues in (("error", errors), ("warning", warnings)):
            for issue in issues:
                key = -1 if issue.item is None else issue.item
                field = f"{issue.field}: " if issue.field else ""
                self.issues.setdefault(key, []).append(f"{kind}: {field}{issue.message}")

    # ------------------------------------------------------------------ text <-> item
    def to_text(self, item) -> str:
        """The one-line form of an item, which `parse` reads back."""
        if isinstance(item, RawItem):
            raise EditError("a raw item cannot be edited here; edit the file")
        words = [SHORT[type(item)]]
        pos = position_of(item)
        if pos is not None:
            e, n = self.local(pos[0], pos[1])
            words += [f"e={_fmt(e)}", f"n={_fmt(n)}"]
        if isinstance(item, Waypoint | Takeoff | Land | Hold) and math.isfinite(item.alt_m):
            if item.depth_m is not None:
                words.append(f"depth={_fmt(item.depth_m)}")
            elif item.alt_m or isinstance(item, Takeoff):
                words.append(f"alt={_fmt(item.alt_m)}")
        if isinstance(item, Waypoint) and item.hold_s:
            words.append(f"hold={_fmt(item.hold_s)}")
        if isinstance(item, Hold):
            words.append(_fmt(item.seconds))
        if isinstance(item, SetDomain):
            words.append(str(item.target))
        if isinstance(item, ChangeSpeed):
            words.append(_fmt(item.speed_mps))
        if isinstance(item, Jump):
            words += [f"to={item.target}", f"repeat={item.repeat}"]
        if item.name:
            words.append(f"name={item.name}")
        if item.domain is not None:
            words.append(f"leg={item.domain}")
        return " ".join(words)

    def parse(self, text: str):
        """An item from its one-line form; EditError names the word that is wrong."""
        words = text.split()
        if not words:
            raise EditError("empty: type an item, e.g. 'wp e=40 n=0 alt=5'")
        kind = KINDS.get(words[0].lower())
        if kind is None:
            raise EditError(f"{words[0]!r}: unknown kind (known: {', '.join(sorted(KINDS))})")
        values: dict[str, str] = {}
        for word in words[1:]:
            key, sep, value = word.partition("=")
            if not sep:
                if kind not in BARE or BARE[kind] in values:
                    raise EditError(f"{word!r}: expected key=value")
                key, value = BARE[kind], word
            if not value:
                raise EditError(f"{word!r}: no value after '='")
            values[key.lower()] = value
        return self._build(kind, values)

    def _build(self, kind, values: dict[str, str]):
        def number(key: str) -> float:
            try:
                v = float(values.pop(key))
            except ValueError:
                raise EditError(f"{key}: not a number") from None
            if not math.isfinite(v):
                raise EditError(f"{key}: must be finite")
            return v

        kw: dict[str, object] = {}
        has_e, has_n = "e" in values, "n" in values
        if has_e != has_n:
            raise EditError("a position needs both e= and n=")
        if has_e:
            if kind in (ReturnHome, ChangeSpeed, Jump, SetDomain):
                raise EditError(f"{SHORT[kind]} has no position")
            kw["lat"], kw["lon"] = self.geodetic(number("e"), number("n"))
        elif kind is Waypoint:
            raise EditError("wp needs a position: e=EAST n=NORTH (metres from home)")
        if "depth" in values:
            if "alt" in values:
                raise EditError("give alt= or depth=, not both")
            depth = number("depth")
            if depth <= 0:
                raise EditError("depth: must be positive metres below the surface")
            kw["alt_m"] = -depth
        for key in list(values):
            if key in ("name", "leg"):
                continue
            field = ALIASES.get(key)
            if field is None:
                raise EditError(f"{key}: unknown field for {SHORT[kind]}")
            if field == "target" and kind is SetDomain:
                try:
                    kw["target"] = Domain(values.pop(key).lower())
                except ValueError:
                    raise EditError(f"{key}: not a domain ({DOMAIN_NAMES})") from None
                continue
            if field in ("target", "repeat"):
                value = number(key)
                if not value.is_integer():
                    raise EditError(f"{key}: must be a whole number")
                kw[field] = int(value)
                continue
            kw[field] = number(key)
        if "name" in values:
            kw["name"] = values.pop("name")
        if "leg" in values:
            try:
                kw["domain"] = Domain(values.pop("leg").lower())
            except ValueError:
                raise EditError(f"leg: not a domain ({DOMAIN_NAMES})") from None
        required = {Takeoff: "alt_m", Hold: "seconds", SetDomain: "target",
                    ChangeSpeed: "speed_mps", Jump: "target"}.get(kind)
        if required and required not in kw:
            raise EditError(f"{SHORT[kind]} needs {required.split('_')[0]}")
        try:
            return kind(**kw)
        except TypeError as exc:
            raise EditError(f"{SHORT[kind]}: {exc}") from None

    # ------------------------------------------------------------------ edits
    def _check(self, index: int, allow_end: bool = False) -> None:
        top = len(self.plan.items) + (1 if allow_end else 0)
        if not 0 <= index < top:
            raise EditError(f"item {index}: no such item (plan has {len(self.plan.items)})")

    def _renumber(self, mapping) -> None:
        """Point each jump at its target's new index (mapping: old -> new or None)."""
        items = self.plan.items
        for i, item in enumerate(items):
            if isinstance(item, Jump):
                new = mapping(item.target)
                if new is not None and new != item.target:
                    items[i] = replace(item, target=new)

    def replace_item(self, index: int, item) -> None:
        self._check(index)
        self.plan.items[index] = item
        self.dirty = True

    def insert(self, index: int, item) -> int:
        self._check(index, allow_end=True)
        self._renumber(lambda t: t + 1 if t >= index else t)
        self.plan.items.insert(index, item)
        self.dirty = True
        return index

    def append(self, item) -> int:
        return self.insert(len(self.plan.items), item)

    def delete(self, index: int) -> None:
        self._check(index)
        del self.plan.items[index]
        self._renumber(lambda t: t - 1 if t > index else t)
        self.dirty = True

    def move(self, index: int, delta: int) -> int:
        """Move an item up (-1) or down (+1); returns its new index."""
        self._check(index)
        new = min(max(index + delta, 0), len(self.plan.items) - 1)
        if new == index:
            return index
        order = list(range(len(self.plan.items)))
        order.insert(new, order.pop(index))
        where = {old: pos for pos, old in enumerate(order)}
        item = self.plan.items.pop(index)
        self.plan.items.insert(new, item)
        self._renumber(lambda t: where.get(t))
        self.dirty = True
        return new
