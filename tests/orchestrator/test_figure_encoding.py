"""A continuous setting is a colour on one scale: Fig. 5 and the comparison's Fig. 5 panels
colour every trial by its own amplitude, read off a labelled colour bar in degrees.

Independent check: each drawn marker's colour, read back from the matplotlib artists, is
inverted through the colour bar's own colormap and norm (the colours the bar paints) and
must give back the amplitude the trial was stored with (``figure_data``'s inputs), with
distinct amplitudes distinct and the mapping monotone. The old figure binned nine
amplitudes into six series and drew 11 and 20.8 deg alike.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.collections import PathCollection

from orchestrator.reports.figure_style import FigureOptions, pyplot
from tests.testing.figure_data import (
    AMPLITUDES,
    F0,
    compared_runs,
    figure_store,
    irregular_settings,
)


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return figure_store(tmp_path_factory.mktemp("colours") / "figs.db")


def draw(db: Path, which: str) -> Any:
    from orchestrator.reports.compare import comparison
    from orchestrator.reports.compare_figure import comparison_figure
    from orchestrator.reports.figures import fig5_figure

    runs = compared_runs(db, *(("irregular",) if which == "fig5" else ("cmp-a", "cmp-b")))
    if which == "fig5":
        return fig5_figure(runs[0].trials, F0, FigureOptions())
    return comparison_figure(comparison(runs), runs, FigureOptions())


@pytest.mark.parametrize("which", ["fig5", "compare"])
def test_each_trial_is_coloured_by_its_amplitude_on_the_colour_bar(db: Path, which: str) -> None:
    fig = draw(db, which)
    try:
        fig.canvas.draw()
        bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
        assert len(bars) == 1, "one colour bar: the amplitude's"
        assert bars[0].get_ylabel() == "amplitude A (deg)"
        # The colours the bar paints, and the norm that places them (the figure's own).
        solids = [c for c in bars[0].collections if c.get_array() is not None]
        cmap, norm = solids[0].get_cmap(), solids[0].norm
        lut = cmap(np.linspace(0.0, 1.0, 4096))[:, :3]
        # Each trial by its frequency (distinct in the inputs): its stored amplitude.
        stored = {round(f / F0, 6): a for f, a, _tip, _true in irregular_settings()}
        read: dict[float, list[float]] = {}
        fig5_axes = [ax for ax in fig.axes if ax.get_xlabel().startswith("f / f0")]
        assert len(fig5_axes) == 3
        for ax in fig5_axes:
            for points in (c for c in ax.collections if isinstance(c, PathCollection)):
                colours = np.broadcast_to(points.get_edgecolors(), (len(points.get_offsets()), 4))
                for (x, _y), rgba in zip(points.get_offsets(), colours, strict=True):
                    u = int(np.argmin(np.sum((lut - rgba[:3]) ** 2, axis=1))) / 4095
                    read.setdefault(stored[round(float(x), 6)], []).append(u)
        assert set(read) == set(AMPLITUDES)  # every trial drawn, each amplitude found
        span = norm.vmax - norm.vmin
        for amplitude, shades in read.items():
            back = [float(norm.inverse(u)) for u in shades]
            # To within one of the colormap's N colours (a colormap is a table).
            assert back == pytest.approx([amplitude] * len(back), abs=span / cmap.N), amplitude
        in_order = [read[a][0] for a in sorted(read)]
        assert all(np.diff(in_order) > 0)  # distinct amplitudes, distinct colours, in order
    finally:
        pyplot().close(fig)
