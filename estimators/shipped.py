"""Where a checkpoint named in a campaign file or on the command line lives.

One rule, by spelling alone: a bare name (no folder separator, no dot, e.g.
``dragonskin-affine``) is a checkpoint shipped in ``estimators/frozen/``; anything else is a
path, relative to ``relative_to`` (the campaign file's folder) when one is given, else to the
working directory. What happens to sit in the working directory never changes what a name
means. Standard library only: ``tentacle check`` resolves a campaign's checkpoint without
importing numpy.
"""

from __future__ import annotations

from pathlib import Path

FROZEN_DIR = Path(__file__).resolve().parent / "frozen"
CHECKPOINT_SUFFIX = ".safetensors"


def shipped_names() -> list[str]:
    """Names of the checkpoints shipped in estimators/frozen/ (e.g. 'dragonskin-affine')."""
    return sorted(p.stem for p in FROZEN_DIR.glob(f"*{CHECKPOINT_SUFFIX}"))


def default_for_material(material: str) -> str | None:
    """The shipped estimator a campaign on ``material`` scores with when it names none: the
    affine one trained on that material (``ecoflex-affine``); None if none is shipped."""
    name = f"{material}-affine"
    return name if name in shipped_names() else None


def is_shipped_name(spec: str | Path) -> bool:
    """Whether ``spec`` is spelt as a shipped checkpoint's name rather than as a path."""
    return isinstance(spec, str) and not any(c in spec for c in "/\\.")


def checkpoint_path(spec: str | Path, relative_to: Path | None = None) -> Path:
    """The file ``spec`` names; it may not exist (the caller says so, naming the field).

    Args:
        spec: a shipped name (``dragonskin-affine``) or a file path.
        relative_to: the folder a relative path is read from (a campaign file's folder);
            ``None`` for the working directory.
    """
    if is_shipped_name(spec):
        return FROZEN_DIR / f"{spec}{CHECKPOINT_SUFFIX}"
    path = Path(spec).expanduser()
    if not path.is_absolute() and relative_to is not None:
        path = relative_to / path
    return path


def find_checkpoint(spec: str | Path, relative_to: Path | None = None) -> Path:
    """:func:`checkpoint_path`, which must be a file; a ValueError naming ``spec`` otherwise."""
    path = checkpoint_path(spec, relative_to)
    if path.is_file():
        return path
    if is_shipped_name(spec):
        raise ValueError(
            f"{spec}: no shipped estimator of that name "
            f"(shipped: {', '.join(shipped_names()) or 'none'}; a file path needs a suffix "
            f"or a folder, e.g. ./{spec}{CHECKPOINT_SUFFIX})"
        )
    raise ValueError(
        f"{spec}: no such checkpoint file, nor a shipped estimator "
        f"(shipped: {', '.join(shipped_names()) or 'none'})"
    )
