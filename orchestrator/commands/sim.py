"""``tentacle sim serve``: the compiled firmware under simavr served on a pty, under the device
names a lab's programs use (rehearse on the twin's firmware, docs/quickstart-real-rig.md).

The board runs in this process's child (drivers.sim.served_board) until SIGTERM or Ctrl-C;
``--link PATH`` and ``--serial SERIAL`` (a by-id link) point at its pty meanwhile, and are
removed at the end. No torch here.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from orchestrator.console.terminal import say
from orchestrator.errors import RunFailed, UserInputError

app = typer.Typer(help="The simulated rigs served to other programs: rehearse without hardware.")


def _links(link: Path | None, serial: str | None, by_id: Path | None) -> list[Path]:
    from drivers.sim.served_board import by_id_link, check_link_place
    from drivers.usb_port import USB_PREFIX, by_id_dir, usb_serial

    if link is None and serial is None:
        raise UserInputError("give --link PATH, --serial SERIAL or both: where to serve the board")
    if by_id is not None and serial is None:
        raise UserInputError("--by-id: only with --serial (the by-id link names the serial)")
    paths = [] if link is None else [link]
    if serial is not None:
        try:
            usb_serial(USB_PREFIX + serial)
        except ValueError as exc:
            raise UserInputError(f"--serial: {exc}") from None
        folder = by_id or by_id_dir()
        if not folder.is_dir():
            raise UserInputError(
                f"--by-id: folder {folder} does not exist (make it, and name it to the other "
                "programs with TENTACLE_SERIAL_BY_ID)"
            )
        paths.append(by_id_link(folder, serial))
    for path in paths:
        try:
            check_link_place(path)
        except ValueError as exc:
            raise UserInputError(str(exc)) from None
    return paths


@app.command()
def serve(
    url: Annotated[str, typer.Argument(help="The board: simavr://PRESET[?seed=N&...].")],
    link: Annotated[
        Path | None, typer.Option("--link", help="A symlink to the board's pty, made here.")
    ] = None,
    serial: Annotated[
        str | None,
        typer.Option("--serial", help="Also serve it as usb:SERIAL (a by-id link to the pty)."),
    ] = None,
    by_id: Annotated[
        Path | None,
        typer.Option(
            "--by-id", help="The by-id folder for --serial (default: TENTACLE_SERIAL_BY_ID's)."
        ),
    ] = None,
    truth_dir: Annotated[
        Path | None,
        typer.Option("--truth-dir", help="Write each finished wave's ground truth here (.npz)."),
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Announce the pty and links as one JSON line.")
    ] = False,
) -> None:
    """Serve the compiled firmware under simavr on a pty until SIGTERM or Ctrl-C.

    Other programs open the board by --link's path, or as usb:SERIAL with
    TENTACLE_SERIAL_BY_ID naming the --by-id folder, and may close and reopen it: the board
    runs on, in real time, as one on a USB cable. Lines on stdin: ``hang GRAMS`` hangs a
    known mass on the load cell (``rig calibrate``'s load step), ``hang 0`` takes it off.

    Example:

      tentacle sim serve "simavr://dragonskin?seed=1" --link tty-rig --serial A10K7QX2 --by-id ids
    """
    from serial.serialutil import SerialException

    from drivers.sim.served_board import Served
    from drivers.sim.served_board import serve as serve_board

    if not url.startswith("simavr://"):
        raise UserInputError(f"{url!r}: only the compiled firmware is served (simavr://PRESET)")
    paths = _links(link, serial, by_id)
    if truth_dir is not None and not truth_dir.is_dir():
        raise UserInputError(f"--truth-dir: folder {truth_dir} does not exist")

    def ready(served: Served) -> None:
        names = [str(p) for p in served.links]
        port = None if serial is None else f"usb:{serial}"
        if json_out:
            print(json.dumps({"pty": served.pty, "links": names, "port": port}), flush=True)
        else:
            also = f", as {port}" if port else ""
            print(f"serving {url} on {served.pty}: {', '.join(names)}{also}", flush=True)
            say("SIGTERM or Ctrl-C ends it")

    try:
        serve_board(url, paths, truth_dir=truth_dir, on_ready=ready, control=sys.stdin.fileno())
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
    except SerialException as exc:
        raise RunFailed(str(exc)) from None
