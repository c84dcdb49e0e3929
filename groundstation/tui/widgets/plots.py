"""Time plots of altitude or depth, power and attitude (textual-plotext), from the bounded
history in the snapshot. Redrawn at most `MAX_HZ` and only while visible: plotting is the
most expensive thing on the screen."""

from __future__ import annotations

import math
import time

from textual.containers import Vertical
from textual_plotext import PlotextPlot

from groundstation.tui.snapshot import Snapshot

MAX_HZ = 2.0


def _clean(t: tuple[float, ...], v: tuple[float, ...]) -> tuple[list[float], list[float]]:
    pairs = [(a, b) for a, b in zip(t, v, strict=False) if math.isfinite(b)]
    if not pairs:
        return [], []
    t0 = pairs[-1][0]
    return [a - t0 for a, _ in pairs], [b for _, b in pairs]


class Plots(Vertical):
    DEFAULT_CSS = "Plots { height: 1fr; } Plots PlotextPlot { height: 1fr; }"

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._last = 0.0
        self.drawn = 0  # redraws, for tests

    def compose(self):
        yield PlotextPlot(id="plot-alt")
        yield PlotextPlot(id="plot-power")
        yield PlotextPlot(id="plot-att")

    def show(self, s: Snapshot, force: bool = False) -> None:
        now = time.monotonic()
        if not force and (now - self._last < 1.0 / MAX_HZ or not self.is_on_screen):
            return
        self._last = now
        ser = s.series
        t = ser.t
        specs = (("#plot-alt", "depth / altitude (m)", ("alt",)),
                 ("#plot-power", "power (W)", ("power",)),
                 ("#plot-att", "roll / pitch (deg)", ("roll", "pitch")))
        for selector, title, names in specs:
            widget = self.query_one(selector, PlotextPlot)
            plt = widget.plt
            plt.clear_data()
            plt.clear_figure()
            plt.title(title)
            for name in names:
                x, y = _clean(t, ser.values.get(name, ()))
                if x:
                    plt.plot(x, y, label=name if len(names) > 1 else None, marker="braille")
            plt.xlabel("s")
            widget.refresh()
        self.drawn += 1
