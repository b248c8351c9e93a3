"""Every figure the project draws, at every journal width: no text cut at the figure's edge,
no text on another.

The figures are built by the functions that ``results plot``, ``results compare --plot`` and
``twin sweep --plot`` save (``figure_style.save`` writes them at their own size, no tight
box: what lies outside the figure here is cut in the file). The independent truth is
matplotlib's own measure of the drawn text: each text artist's ``get_window_extent`` on the
figure's renderer, in pixels, against the figure's ``bbox`` and each other. Measured: the
titles (suptitle, panel titles), axis labels, visible tick labels, offset texts, legends,
colour-bar labels and annotations.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from matplotlib.text import Text

from orchestrator.reports.figure_style import WIDTHS_IN, FigureOptions
from orchestrator.store import Store
from tests.testing.figure_data import figure_store

PX = 1.0  # slack in pixels (at 100 dpi) for rounding in the text's extent
FIGURES = (
    "fig5",
    "fig5-sweep",
    "fig5d",
    "posterior",
    "trial",
    "compare",
    "compare-no-twin",
    "twin-sweep",
    "pareto",
    "fig6",
    "fig7",
)


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return figure_store(tmp_path_factory.mktemp("layout") / "figs.db")


def campaign(store: Store, name: str) -> tuple[Any, list[Any], Any]:
    from orchestrator.config import config_from_stored

    record = store.get_campaign(name)
    assert record is not None
    return record, store.trials(record.id), config_from_stored(record.yaml_text, name)


def compare_figure(store: Store, db: Path, options: FigureOptions, twin: bool) -> Any:
    from orchestrator.reports.compare import Compared, comparison
    from orchestrator.reports.compare_figure import comparison_figure

    runs = [Compared(n, str(db), *campaign(store, n)) for n in ("cmp-a", "cmp-b")]
    doc = comparison(runs, optimum=math.radians(60.0) if twin else None)
    return comparison_figure(doc, runs, options)


def twin_rows() -> list[dict[str, float]]:
    """A sweep's rows as ``twin sweep`` makes them (SI), from closed forms of the setting."""
    rows = []
    for a_deg in (10.0, 20.0, 30.0):
        for k in range(15):
            ratio = 0.1 + 0.1 * k
            peak = math.exp(-((ratio - 0.9) ** 2) / 0.1)
            rows.append(
                {
                    "ratio": ratio,
                    "amplitude_rad": math.radians(a_deg),
                    "thrust_mean_n": 0.001 * a_deg * ratio**2,
                    "tip_deflection_rad": math.radians(a_deg) * (1 + peak),
                    "twi": 0.2 + 0.6 * peak,
                }
            )
    return rows


def build(name: str, db: Path, width_in: float) -> Any:
    from orchestrator.commands.twin import sweep_figure
    from orchestrator.reports.figures import fig5_figure, posterior_figure, trial_figure
    from orchestrator.reports.modes import modes_figure

    options = FigureOptions(width_in=width_in)
    if name == "twin-sweep":
        return sweep_figure(twin_rows(), "dragonskin", 3.2, options, "TWI (root-frame angle)")
    with Store.open(f"sqlite:///{db}", create=False) as store:
        if name in ("fig6", "fig7"):
            from orchestrator.reports.robot_figures import robot_figure

            robot = {"fig6": "robot-static", "fig7": "robot-free"}[name]
            return robot_figure(*campaign(store, robot)[1:], options)
        if name.startswith("compare"):
            return compare_figure(store, db, options, twin=name == "compare")
        _record, trials, config = campaign(store, "sweep" if name == "fig5-sweep" else "irregular")
        if name.startswith("fig5") and name != "fig5d":
            return fig5_figure(trials, config.f0_hz, options)
        if name == "fig5d":
            return modes_figure(store, trials, config, options)
        if name == "posterior":
            return posterior_figure(trials, config, options)
        if name == "pareto":
            return pareto(trials, config, options)
        return trial_figure(store, trials[-1], config.length_m, options)


def pareto(trials: list[Any], config: Any, options: FigureOptions) -> Any:
    """The Pareto figure of the stored trials as two objectives (TWI, thrust), with a made-up
    true front (a quarter circle through the trials' ranges)."""
    import numpy as np

    from orchestrator.config.outcomes import ObjectiveItem
    from orchestrator.reports.pareto import pareto_report
    from orchestrator.reports.pareto_figure import pareto_figure

    two = [ObjectiveItem(metric="twi"), ObjectiveItem(metric="thrust")]
    config = config.model_copy(update={"objectives": two})
    angle = np.linspace(0, math.pi / 2, 20)
    front = np.stack([0.2 + 0.7 * np.cos(angle), 0.01 + 0.1 * np.sin(angle)], -1)
    return pareto_figure(trials, pareto_report(config, trials), options, front)


def tick_labels(axis: Any) -> Iterator[Text]:
    """The tick labels drawn: those of ticks inside the view interval, both sides."""
    lo, hi = sorted(axis.get_view_interval())
    span = (hi - lo) * 1e-9
    for locs, ticks in (
        (axis.get_majorticklocs(), axis.get_major_ticks),
        (axis.get_minorticklocs(), axis.get_minor_ticks),
    ):
        for loc, tick in zip(locs, ticks(len(locs)), strict=True):
            if lo - span <= loc <= hi + span and tick.get_visible():
                yield tick.label1
                yield tick.label2


def texts(fig: Any) -> list[tuple[str, Text]]:
    """(where, text artist) of every text the figure draws."""
    found: list[tuple[str, Text]] = [("figure", t) for t in fig.texts]
    for legend in fig.legends:
        found += [("figure legend", t) for t in legend.get_texts()]
    for n, ax in enumerate(fig.axes):
        if not ax.get_visible():
            continue
        where = f"axes {n} {ax.get_label()}".strip()
        found += [(where, c) for c in ax.get_children() if isinstance(c, Text)]
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_visible():
                found += [(where, axis.label), (where, axis.get_offset_text())]
                found += [(f"{where} ticks", t) for t in tick_labels(axis)]
        if ax.get_legend() is not None:
            found += [(f"{where} legend", t) for t in ax.get_legend().get_texts()]
    return [(w, t) for w, t in found if t.get_visible() and t.get_text().strip()]


def overlap_px(a: Any, b: Any) -> float:
    """The smaller side of two boxes' intersection, in pixels (<= 0: apart)."""
    return min(min(a.x1, b.x1) - max(a.x0, b.x0), min(a.y1, b.y1) - max(a.y0, b.y0))


@pytest.mark.parametrize("width", sorted(WIDTHS_IN))
@pytest.mark.parametrize("name", FIGURES)
def test_no_text_is_cut_or_drawn_on_another(name: str, width: str, db: Path) -> None:
    from orchestrator.reports.figure_style import pyplot

    fig = build(name, db, WIDTHS_IN[width])
    assert fig is not None, name
    try:
        assert fig.get_figwidth() == pytest.approx(WIDTHS_IN[width])  # the journal's width
        fig.set_dpi(100)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        boxes = [(f"{w}: {t.get_text()!r}", t.get_window_extent(renderer)) for w, t in texts(fig)]
        assert len(boxes) > 10, boxes  # the measure found the figure's texts
        page = fig.bbox
        cut = [
            label
            for label, b in boxes
            if b.x0 < page.x0 - PX
            or b.x1 > page.x1 + PX
            or b.y0 < page.y0 - PX
            or b.y1 > page.y1 + PX
        ]
        assert not cut, f"{name} at {width}: cut at the figure's edge: {cut}"
        on_another = [
            (la, lb)
            for (la, a), (lb, b) in itertools.combinations(boxes, 2)
            if overlap_px(a, b) > PX
        ]
        assert not on_another, f"{name} at {width}: texts on each other: {on_another}"
    finally:
        pyplot().close(fig)
