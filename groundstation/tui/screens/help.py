"""The help screen: every key, by panel."""

from __future__ import annotations

from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

KEYS = """\
[b]Anywhere[/b]
  A L U S   domain air / land / underwater / surface (confirm, interlocks)
  a         arm or disarm (confirm)      m   control mode (AVAILABLE_MODES)
  t         take off (confirm)           d   land here
  g         start the mission (confirm)  R   return to launch
  h         pause the mission (hold)     r   resume the mission
  p         parameters      ?  this help      q  quit (confirm)
  ctrl+p    command palette: every action by name
  1 2 3 4   map / plots / mission / messages      F2 next panel
  i k       sticks forward / back one step  j l  yaw left / right    b  centre (stop)
            (Land and Surface Manual, Air Position and Altitude, Underwater Depth Hold)
[b]Map[/b]
  + -  zoom     arrows  pan     c  centre on the vehicle     f  fit the plan
[b]Mission[/b]
  e edit   I insert   n add   x delete   [ ] move up/down
  o load   w save     v validate         u upload   D download
  items:  wp e=40 n=0 alt=5   wp e=60 n=0 depth=1.2   takeoff alt=5
          land   domain air   hold 10   speed 1.5   jump to=2 repeat=1
[b]Parameters[/b]
  type to search   Enter edits (range checked)   ctrl+s save   ctrl+o load
[b]Dialogs[/b]
  y / n confirm    1-9 or arrows + Enter choose    Enter OK    Esc cancel
"""


class HelpScreen(ModalScreen[None]):
    DEFAULT_CSS = """
    HelpScreen { align: center middle; }
    HelpScreen > VerticalScroll { width: 80; max-width: 98%; height: auto; max-height: 96%;
        border: thick $accent; background: $surface; padding: 0 1; }
    """
    BINDINGS = [Binding("escape,q,question_mark,f1", "close", "Close")]

    def compose(self):
        with VerticalScroll():
            yield Static(KEYS, id="help-text")

    def action_close(self) -> None:
        self.dismiss(None)
