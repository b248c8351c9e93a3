"""One look for every figure the project draws, and the options that size and save them.

The style (``STYLE``: matplotlib rcParams) is a journal's: 8 pt text, thin lines, a light
grid, no top/right spines, colour-blind-safe colours (Okabe and Ito). Widths follow the
common journal columns: ``single`` 3.5 in (89 mm) and ``double`` 7.2 in (183 mm); a figure
keeps its width exactly (no tight bounding box), so ``--width`` inches at ``--dpi`` gives
that many pixels across a PNG. PDF and SVG are vector files and carry no creation date, so
the same data give the same bytes.

matplotlib is imported inside the functions: importing this module is cheap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchestrator.errors import UserInputError

FORMATS: tuple[str, ...] = ("png", "pdf", "svg")
WIDTHS_IN: dict[str, float] = {"single": 3.5, "double": 7.2}
DEFAULT_DPI = 300.0
# Okabe & Ito's palette, distinguishable with the common colour-vision deficiencies.
COLOURS = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")

STYLE: dict[str, Any] = {
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "legend.frameon": False,
    "figure.titlesize": 9,
    "lines.linewidth": 1.0,
    "lines.markersize": 4,
    "axes.linewidth": 0.6,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.prop_cycle": None,  # set in _rc() (needs matplotlib's cycler)
    "errorbar.capsize": 1.5,
    "savefig.facecolor": "white",
    "pdf.fonttype": 42,  # TrueType in the PDF: editable text in a journal's tools
    "svg.fonttype": "none",  # text stays text in the SVG
    "svg.hashsalt": "tentacle",  # stable element ids: the same figure gives the same SVG
}


@dataclass(frozen=True)
class FigureOptions:
    """How a figure is written: file format, resolution (raster formats) and width."""

    fmt: str = "png"
    dpi: float = DEFAULT_DPI
    width_in: float = WIDTHS_IN["double"]

    def path(self, folder: Path, stem: str) -> Path:
        return folder / f"{stem}.{self.fmt}"


def parse_width(text: str | None, default: str = "double") -> float:
    """``single``, ``double`` or a width in inches (1 to 20) -> inches."""
    value = (text or default).strip().lower()
    if value in WIDTHS_IN:
        return WIDTHS_IN[value]
    try:
        inches = float(value.removesuffix("in"))
    except ValueError:
        raise UserInputError(
            f"--width: expected single, double or inches (e.g. 5.5), got {text!r}"
        ) from None
    if not (math.isfinite(inches) and 1.0 <= inches <= 20.0):
        raise UserInputError(f"--width: {inches:g} in is outside 1 to 20 inches")
    return inches


def figure_options(
    fmt: str | None = None,
    dpi: float | None = None,
    width: str | None = None,
    *,
    default_width: str = "double",
) -> FigureOptions:
    """Checked options from the CLI's ``--format``, ``--dpi`` and ``--width``."""
    chosen = (fmt or "png").lower()
    if chosen not in FORMATS:
        raise UserInputError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    resolution = DEFAULT_DPI if dpi is None else float(dpi)
    if not (math.isfinite(resolution) and 50.0 <= resolution <= 1200.0):
        raise UserInputError(f"--dpi: {resolution:g} is outside 50 to 1200")
    return FigureOptions(chosen, resolution, parse_width(width, default_width))


def format_of_path(path: Path, fmt: str | None) -> str:
    """The format of a figure file: its suffix's, which ``--format`` (if given) must match."""
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise UserInputError(
            f"{path}: a figure is written as {', '.join(FORMATS)}; name the file after its "
            f"format (e.g. {path.with_suffix('.png').name})"
        )
    if fmt is not None and fmt.lower() != suffix:
        raise UserInputError(f"{path}: the suffix says {suffix} but --format says {fmt}")
    return suffix


def _rc() -> dict[str, Any]:
    from cycler import cycler

    return {**STYLE, "axes.prop_cycle": cycler(color=COLOURS)}


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend with the project's style applied."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    style: Any = _rc()  # keys checked by matplotlib itself when set
    plt.rcParams.update(style)
    return plt


def sequential_cmap() -> Any:
    """viridis without its palest yellow, which vanishes on white: a continuous setting."""
    import numpy as np
    from matplotlib.colors import ListedColormap

    return ListedColormap(pyplot().get_cmap("viridis")(np.linspace(0.0, 0.85, 256)))


def amplitude_scale(amplitudes_deg: Any) -> Any:
    """The colour scale of the amplitude (deg) over the values drawn: a ScalarMappable.

    A continuous setting is a colour on one scale, read off its colour bar, never a marker
    or a colour per bin: 11 and 20.8 deg never look alike, and nearby amplitudes look near.
    """
    import numpy as np
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    values = np.asarray(amplitudes_deg, dtype=float)
    values = values[np.isfinite(values)]
    lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    if hi - lo < 1e-9:
        lo, hi = lo - 1.0, hi + 1.0  # one amplitude: a scale around it
    return ScalarMappable(Normalize(lo, hi), sequential_cmap())


def amplitude_colourbar(fig: Any, scale: Any, axes: Any) -> Any:
    """The amplitude's labelled colour bar beside ``axes`` (in degrees)."""
    bar = fig.colorbar(scale, ax=axes, shrink=0.9, aspect=30)
    bar.set_label("amplitude A (deg)")
    return bar


def wrapped(text: str, width_in: float, points: float) -> str:
    """``text`` broken at spaces into lines that fit ``width_in`` inches at ``points`` pt
    (a character of the sans-serif is at most about 0.6 em wide on average)."""
    import textwrap

    chars = max(int(width_in * 72.0 / (0.6 * points)), 12)
    return "\n".join(textwrap.wrap(text, chars)) or text


def suptitle(fig: Any, text: str) -> None:
    """A figure's title, on as many lines as its width needs (a single column's too)."""
    points = float(pyplot().rcParams["figure.titlesize"])
    fig.suptitle(wrapped(text, fig.get_figwidth() - 0.2, points))


def panel_letter(ax: Any, letter: str, title: str = "") -> None:
    """``(a) title`` at the top left of a panel, in bold letters as journals set them."""
    text = f"({letter})" + (f" {title}" if title else "")
    ax.set_title(text, loc="left", fontweight="bold" if not title else "normal")


def save(fig: Any, path: Path, options: FigureOptions) -> Path:
    """Write ``fig`` to ``path`` at its own size (no tight box), then close it."""
    plt = pyplot()
    metadata = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}.get(options.fmt)
    fig.savefig(path, format=options.fmt, dpi=options.dpi, metadata=metadata)
    plt.close(fig)
    return path
