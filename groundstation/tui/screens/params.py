"""The parameters screen: search, edit with range checks, save and load (.params files).

Ranges and units come from the airframe's parameter metadata (the firmware's declarations,
as PX4 publishes parameters.json); the vehicle checks again and its answer is shown. All
I/O goes up to the app as `ParamsScreen.Requested`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from textual.containers import Vertical
from textual.message import Message
from textual.screen import ModalScreen
from textual.widgets import DataTable, Input, Label

from groundstation.tui.actions import Scope, bindings
from groundstation.tui.screens.dialogs import DIALOG_CSS, PromptScreen, _Dialog

try:  # optional: a ground station installed without the simulator has no metadata
    from sim_backend.params import PARAM_DECLS
except ImportError:
    PARAM_DECLS = ()


@dataclass(frozen=True)
class ParamMeta:
    min: float
    max: float
    unit: str
    description: str
    is_int: bool = False


def load_meta() -> dict[str, ParamMeta]:
    return {d.name: ParamMeta(d.min, d.max, d.unit, d.description, d.is_int)
            for d in PARAM_DECLS}


def check_value(name: str, text: str, meta: ParamMeta | None) -> tuple[float | None, str]:
    """(value, "") or (None, the reason it is refused)."""
    try:
        value = float(text)
    except ValueError:
        return None, f"{name}: {text!r} is not a number"
    if not math.isfinite(value):
        return None, f"{name}: must be finite"
    if meta is not None:
        if not meta.min <= value <= meta.max:
            return None, (f"{name}: {value:g} out of range [{meta.min:g}, {meta.max:g}] "
                          f"{meta.unit}")
        if meta.is_int and not value.is_integer():
            return None, f"{name}: must be a whole number"
    return value, ""


def matches(name: str, meta: ParamMeta | None, query: str) -> bool:
    q = query.strip().lower()
    return not q or q in name.lower() or (meta is not None and q in meta.description.lower())


class ParamsScreen(_Dialog, ModalScreen[None]):
    DEFAULT_CSS = DIALOG_CSS.format(name="ParamsScreen") + """
    ParamsScreen > Vertical { width: 100%; height: 100%; max-height: 100%; }
    ParamsScreen DataTable { height: 1fr; }
    """
    BINDINGS = bindings(Scope.PARAMS)

    class Requested(Message):
        def __init__(self, action: str, args: dict) -> None:
            super().__init__()
            self.action, self.args = action, args

    def __init__(self, params: dict[str, float], meta: dict[str, ParamMeta] | None = None
                 ) -> None:
        super().__init__()
        self.params = dict(params)
        self.meta = load_meta() if meta is None else meta
        self.query_text = ""
        self.shown: list[str] = []

    def compose(self):
        with Vertical():
            yield Label("Parameters  (type to search, Enter on a row edits, ctrl+s save, "
                        "ctrl+o load, ctrl+r reload, Esc close)", classes="title")
            yield Input(placeholder="search", id="param-search")
            yield Label("", id="param-status", classes="hint")
            yield DataTable(id="param-table", cursor_type="row", zebra_stripes=True)

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        for col in ("Name", "Value", "Range", "Unit", "Description"):
            table.add_column(col, key=col)
        self._fill()
        self.query_one(Input).focus()
        self.when_drawn()

    def _fill(self) -> None:
        table = self.query_one(DataTable)
        table.clear()
        self.shown = [n for n in sorted(self.params) if matches(n, self.meta.get(n),
                                                                 self.query_text)]
        for name in self.shown:
            m = self.meta.get(name)
            table.add_row(name, f"{self.params[name]:g}",
                          f"{m.min:g}..{m.max:g}" if m else "", m.unit if m else "",
                          m.description if m else "", key=name)
        self.query_one("#param-status", Label).update(
            f"{len(self.shown)} of {len(self.params)} parameters")

    def show_params(self, params: dict[str, float]) -> None:
        """New values from the vehicle: update cells; rebuild only if the names changed."""
        if not self.ready:
            return  # not composed yet; the next refresh brings the values again
        if set(params) != set(self.params):
            self.params = dict(params)
            self._fill()
            return
        table = self.query_one(DataTable)
        for name, value in params.items():
            if self.params.get(name) != value:
                self.params[name] = value
                if name in self.shown:
                    table.update_cell(name, "Value", f"{value:g}")

    def on_input_changed(self, event: Input.Changed) -> None:
        if event.input.id == "param-search":
            self.query_text = event.value
            self._fill()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "param-search":
            event.stop()
            self.query_one(DataTable).focus()

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()
        self.edit(str(event.row_key.value))

    def edit(self, name: str) -> None:
        meta = self.meta.get(name)

        def check(text: str) -> str | None:
            value, error = check_value(name, text, meta)
            if value is None:
                return error
            self.post_message(self.Requested("param_set", {"name": name, "value": value}))
            return None

        hint = (f"range {meta.min:g}..{meta.max:g} {meta.unit}: {meta.description}"
                if meta else "no range known; the vehicle checks")
        self.app.push_screen(PromptScreen(f"Set {name}", f"{self.params.get(name, 0):g}",
                                          check, hint=hint))

    def _path(self, title: str, action: str) -> None:
        def check(text: str) -> str | None:
            if not text.strip():
                return "give a file name"
            self.post_message(self.Requested(action, {"path": text.strip()}))
            return None

        self.app.push_screen(PromptScreen(title, "vehicle.params", check,
                                          hint="QGroundControl .params file"))

    def action_save(self) -> None:
        self._path("Save parameters to", "params_save")

    def action_load(self) -> None:
        self._path("Load parameters from", "params_load")

    def action_reload(self) -> None:
        self.post_message(self.Requested("params_list", {}))

    def action_close(self) -> None:
        self.dismiss(None)
