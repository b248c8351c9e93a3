"""Readable ``--help`` for every ``tentacle`` command, applied once to the built command tree.

typer, as pinned, labels every flag ``<bool>``, a required argument ``{file}`` and a list
``<list[Path]>``. The conventions of Unix manuals read better: a flag shows no placeholder,
an argument is upper case (``FILE``, ``[FILE]``, ``DATASETS...``), an option's value is a
word for its type (``--out FILE``, ``--epochs INTEGER``). An explicit ``metavar=`` on an
option is kept. ``-h`` works as ``--help`` on every command.
"""

from __future__ import annotations

from typing import Any

HELP_OPTION_NAMES = ["-h", "--help"]
_TYPE_WORDS = {
    "<path>": "PATH",
    "<file>": "FILE",
    "<directory>": "FOLDER",
    "<str>": "TEXT",
    "<int>": "INTEGER",
    "<float>": "NUMBER",
}


def make_readable(command: Any) -> Any:
    """Rewrite the placeholders of ``command`` and its subcommands in place; returns it."""
    from typer import _click
    from typer.core import TyperArgument

    ctx = _click.Context(command, info_name=command.name, help_option_names=HELP_OPTION_NAMES)
    help_option = command.get_help_option(ctx)
    for param in [*command.params, *([help_option] if help_option is not None else [])]:
        if isinstance(param, TyperArgument):
            _readable_argument(param)
        elif getattr(param, "is_flag", False) or getattr(param, "count", False):
            param.metavar = ""  # a flag takes no value: no placeholder
        elif param.metavar is None:
            param.metavar = _word_for(param.display_type(ctx))
    for sub in getattr(command, "commands", {}).values():
        make_readable(sub)
    return command


def _readable_argument(param: Any) -> None:
    name = (param.metavar or param.name or "ARG").upper()
    many = param.nargs != 1
    param.metavar = name + ("..." if many else "")
    shown = param.metavar if param.required else f"[{param.metavar}]"
    # An instance attribute: the usage line shows FILE, not typer's {file}.
    param.get_usage_pieces = lambda ctx: [shown]
    param.display_type_rich = lambda ctx: None  # the name says it; no type column


def _word_for(display_type: str) -> str:
    if display_type.startswith("<list[") or display_type.startswith("<tuple"):
        return "VALUES"
    if "|" in display_type:  # a choice: show the choices themselves
        return "[" + display_type.strip("<>") + "]"
    return _TYPE_WORDS.get(display_type, display_type.strip("<>").upper())
