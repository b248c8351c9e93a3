"""The ``--format``, ``--dpi`` and ``--width`` options of every command that draws a figure."""

from __future__ import annotations

from typing import Annotated

import typer

FormatOption = Annotated[
    str | None,
    typer.Option(
        "--format",
        help="Figure format: png, pdf or svg (default: png, or the file's suffix).",
        metavar="FORMAT",
    ),
]
DpiOption = Annotated[
    float | None,
    typer.Option("--dpi", help="Resolution of PNG figures (default 300).", metavar="DPI"),
]
WidthOption = Annotated[
    str | None,
    typer.Option(
        "--width",
        help="Figure width: single (3.5 in), double (7.2 in, the default) or inches.",
        metavar="WIDTH",
    ),
]
