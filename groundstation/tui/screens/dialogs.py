"""Small modal dialogs: confirm (y/n), prompt (a line of text, checked before it closes)
and choose (one of a list). Keyboard only; mouse works too."""

from __future__ import annotations

from collections.abc import Callable

from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Input, Label, OptionList, Static


class _Dialog:
    """`ready` turns True once the dialog has been drawn with its focus and selection set,
    so a script (or a test) knows its keys will land where they should."""

    ready = False

    def _mark_ready(self) -> None:
        self.ready = True

    def when_drawn(self) -> None:
        self.call_after_refresh(self._mark_ready)


DIALOG_CSS = """
{name} {{ align: center middle; }}
{name} > Vertical {{ width: 76; max-width: 96%; height: auto; max-height: 90%;
    border: thick $accent; background: $surface; padding: 0 1; }}
{name} .title {{ text-style: bold; width: 1fr; }}
{name} .hint {{ color: $text-muted; }}
{name} .error {{ color: $error; text-style: bold; }}
"""


class ConfirmScreen(_Dialog, ModalScreen[bool]):
    """y confirms, n or Esc cancels."""

    DEFAULT_CSS = DIALOG_CSS.format(name="ConfirmScreen")
    BINDINGS = [Binding("y", "answer(True)", "Yes"), Binding("n,escape", "answer(False)", "No")]

    def __init__(self, title: str, body: str, warning: bool = False) -> None:
        super().__init__()
        self.title_text, self.body, self.warning = title, body, warning

    def compose(self):
        with Vertical():
            yield Label(self.title_text, classes="title")
            yield Static(self.body, id="confirm-body", classes="error" if self.warning else "")
            yield Label("y = yes    n / Esc = no", classes="hint")

    def on_mount(self) -> None:
        self.when_drawn()

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


class PromptScreen(_Dialog, ModalScreen[str | None]):
    """A line of text; `check(text)` returns an error to show (the dialog stays) or None
    (accepted: the dialog closes with the text). Esc cancels."""

    DEFAULT_CSS = DIALOG_CSS.format(name="PromptScreen")
    BINDINGS = [Binding("escape", "cancel", "Cancel")]

    def __init__(self, title: str, initial: str = "",
                 check: Callable[[str], str | None] | None = None, hint: str = "") -> None:
        super().__init__()
        self.title_text, self.initial, self.check, self.hint = title, initial, check, hint

    def compose(self):
        with Vertical():
            yield Label(self.title_text, classes="title")
            yield Input(self.initial, id="prompt-input", select_on_focus=False)
            yield Label("", id="prompt-error", classes="error")
            yield Label((self.hint + "    " if self.hint else "") + "Enter = OK  Esc = cancel",
                        classes="hint")

    def on_mount(self) -> None:
        field = self.query_one(Input)
        field.focus()
        field.cursor_position = len(field.value)
        self.when_drawn()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        text = event.value
        error = self.check(text) if self.check is not None else None
        if error:
            self.query_one("#prompt-error", Label).update(error)
            return
        self.dismiss(text)

    def action_cancel(self) -> None:
        self.dismiss(None)


class ChooseScreen(_Dialog, ModalScreen[str | None]):
    """Pick one option with the arrows and Enter, or by its number 1-9; Esc cancels."""

    DEFAULT_CSS = DIALOG_CSS.format(name="ChooseScreen") + """
    ChooseScreen OptionList { height: auto; max-height: 16; }
    """
    BINDINGS = [Binding("escape", "cancel", "Cancel"),
                *(Binding(str(n), f"pick({n - 1})", show=False) for n in range(1, 10))]

    def __init__(self, title: str, options: list[str], current: str | None = None) -> None:
        super().__init__()
        self.title_text, self.options, self.current = title, options, current

    def compose(self):
        with Vertical():
            yield Label(self.title_text, classes="title")
            yield OptionList(*(f"{i + 1 if i < 9 else ' '} {name}"
                               for i, name in enumerate(self.options)), id="choose-list")
            yield Label("1-9 or Up/Down + Enter = choose, Esc = cancel", classes="hint")

    def on_mount(self) -> None:
        lst = self.query_one(OptionList)
        lst.focus()
        self.call_after_refresh(self._highlight_current)

    def _highlight_current(self) -> None:
        lst = self.query_one(OptionList)
        if self.current in self.options:
            lst.highlighted = self.options.index(self.current)
        self.when_drawn()

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        self.dismiss(self.options[event.option_index])

    def action_pick(self, index: int) -> None:
        if index < len(self.options):
            self.dismiss(self.options[index])

    def action_cancel(self) -> None:
        self.dismiss(None)
