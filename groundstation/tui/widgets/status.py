"""The status bar, the warning banner and the vehicle panel: text from a Snapshot."""

from __future__ import annotations

from pathlib import Path

from rich.text import Text
from textual.widgets import Static

from groundstation.tui import format as fmt
from groundstation.tui.snapshot import Snapshot


class _Shown(Static):
    """A Static that updates only when its text changed (no needless repaint)."""

    _last: object = None

    def show_text(self, text: Text | str) -> None:
        key = text.plain if isinstance(text, Text) else text
        if key != self._last:
            self._last = key
            self.update(text)


def status_line(s: Snapshot, width: int = 100) -> Text:
    link = s.link
    t = Text()
    state = {"connected": "LINK OK", "lost": "LINK LOST", "connecting": "LINK ..."}.get(
        link.state, link.state.upper())
    t.append(f" {state} ", style="bold reverse" if link.state == "lost" else "bold")
    t.append(f" hb {fmt.heartbeat_age(link.heartbeat_age_s)}  loss {link.loss_pct:.1f}%  ")
    t.append("SIGNED" if link.signing else "unsigned",
             style="bold" if link.signing else "dim")
    t.append("  ")
    if s.rec.path:
        name = Path(s.rec.path).name
        room = max(width - 62, 12)
        if len(name) > room:
            name = "…" + name[-(room - 1):]
        t.append("● REC ", style="bold red")
        t.append(f"{name} {fmt.size(s.rec.bytes_written)}")
    else:
        t.append("REC off", style="dim")
    t.append("  ")
    t.append("SIM" if link.simulated else "REAL", style="bold reverse")
    return t


class StatusBar(_Shown):
    DEFAULT_CSS = "StatusBar { height: 1; width: 1fr; background: $panel; }"

    def show(self, s: Snapshot) -> None:
        self.show_text(status_line(s, self.size.width or 100))


def warnings(s: Snapshot) -> list[str]:
    """The banner's lines, most urgent first."""
    out = []
    if s.link_lost:
        age = s.link.heartbeat_age_s
        out.append(f"LINK LOST: no heartbeat for {age:.0f} s" if age is not None else
                   "LINK LOST")
    if s.failsafe:
        out.append(f"FAILSAFE: {s.failsafe}")
    if s.critical_battery:
        out.append(f"CRITICAL BATTERY {fmt.num(s.battery_pct, '.0f')} %")
    elif s.low_battery:
        out.append(f"LOW BATTERY {fmt.num(s.battery_pct, '.0f')} %")
    return out


class Banner(_Shown):
    DEFAULT_CSS = """
    Banner { height: auto; width: 1fr; background: $error; color: $text;
             text-style: bold; display: none; }
    Banner.-active { display: block; }
    """

    def show(self, s: Snapshot) -> None:
        lines = warnings(s)
        self.set_class(bool(lines), "-active")
        self.show_text(" !! " + "  |  ".join(lines) + " !!" if lines else "")


MISSION_STATES = {2: "ready", 3: "active", 4: "paused", 5: "done"}


def vehicle_lines(s: Snapshot) -> list[tuple[str, str]]:
    """(label, value) rows of the vehicle panel."""
    domain = (s.domain or "unknown").upper()
    switching = s.transitioning or 0 < s.transition_pct < 100
    label, height = fmt.altitude_or_depth(s.relative_alt, s.depth)
    rpm = " ".join(f"{r:.0f}" for r in s.rpm) if s.rpm else fmt.MISSING
    gps = s.gps_text
    state = MISSION_STATES.get(s.mission_state, "")
    mission = (f"{s.mission_seq}/{s.mission_total} {state}".rstrip()
               if s.mission_total else "none")
    rows = [
        ("Domain", domain + (" (switching)" if switching else "")),
        ("Mode", s.mode),
        ("Armed", "ARMED" if s.armed else "disarmed"),
        ("Landed", fmt.landed(s.domain, s.landed)),
        ("Battery", fmt.battery(s.battery_pct, s.voltage_v, s.power_w)),
        ("Left", f"{fmt.duration(s.remaining_s)} at {fmt.num(s.power_w, '.0f')}W"),
        ("GPS", gps),
        (label, height),
        ("Speed", f"{fmt.num(s.groundspeed, '.1f')} m/s  vz {fmt.num(s.climb, '+.1f')}"),
        ("Heading", f"{fmt.num(s.heading_deg, '.0f')} {fmt.heading_arrow(s.heading_deg)}"),
        ("Attitude", f"r {fmt.degrees(s.roll)} p {fmt.degrees(s.pitch)} "
                     f"y {fmt.degrees(s.yaw)}"),
        ("RPM", rpm),
        ("Position", f"E {fmt.num(s.east, '.1f')} N {fmt.num(s.north, '.1f')}"),
        ("Mission", mission),
    ]
    if switching:
        rows.insert(1, ("Switch", f"{fmt.progress_bar(s.transition_pct, 10)} "
                                  f"{s.transition_pct}%"))
    return rows


class VehiclePanel(_Shown):
    DEFAULT_CSS = """
    VehiclePanel { width: 32; height: 1fr; border: round $primary; padding: 0 1; }
    VehiclePanel:focus { border: double $accent; }
    """
    can_focus = True

    def on_mount(self) -> None:
        self.border_title = "Vehicle"

    def show(self, s: Snapshot) -> None:
        t = Text(no_wrap=True, overflow="ellipsis")  # one row per line, whatever the width
        for i, (label, value) in enumerate(vehicle_lines(s)):
            if i:
                t.append("\n")
            t.append(f"{label:<8} ", style="dim")
            style = ""
            if label == "Armed" and s.armed:
                style = "bold reverse"
            elif label == "Domain":
                style = "bold"
            elif label == "Battery" and s.low_battery:
                style = "bold reverse"
            t.append(value, style=style)
        self.show_text(t)

