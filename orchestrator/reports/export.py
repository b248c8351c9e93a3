"""Where ``tentacle results export`` writes, and how, so that nothing is lost or half-written.

- The format follows the file's suffix (``.csv``, ``.json``, ``.parquet``/``.pq``); a
  ``--format`` that disagrees with the suffix, or a suffix that is none of these, is refused
  rather than writing one format under another's name.
- ``-`` is stdout. Any other target must be a new file, or an existing regular file with
  ``force``; the results database, its journal files and its log are never a target.
- The file is written to a temporary file in the same folder and renamed over the target
  (``os.replace``, atomic on one filesystem): a reader sees the old file or the whole new one,
  and a failed write (disk full, no permission) leaves the target as it was.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from orchestrator.errors import UserInputError

STDOUT = "-"
SUFFIX_FORMATS: dict[str, str] = {
    ".csv": "csv",
    ".json": "json",
    ".parquet": "parquet",
    ".pq": "parquet",
}
FORMATS: tuple[str, ...] = ("csv", "json", "parquet")


def export_format(out: str, fmt: str | None) -> str:
    """The format to write to ``out``: the suffix's, which ``--format`` (if given) must match."""
    if fmt is not None:
        fmt = fmt.lower()
        if fmt not in FORMATS:
            raise UserInputError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if out == STDOUT:
        return fmt or "csv"
    suffix = Path(out).suffix.lower()
    implied = SUFFIX_FORMATS.get(suffix)
    known = ", ".join(SUFFIX_FORMATS)
    if suffix and implied is None:
        raise UserInputError(
            f"--out {out}: {suffix!r} is not an export format's suffix ({known}); name the "
            "file after its format"
        )
    if implied is None:  # no suffix at all: the format must be said
        if fmt is None:
            raise UserInputError(f"--out {out}: no suffix to tell the format; add one ({known})")
        return fmt
    if fmt is not None and fmt != implied:
        raise UserInputError(
            f"--out {out}: the suffix says {implied} but --format says {fmt}; make them agree"
        )
    return implied


def sqlite_files(db_url: str) -> list[Path]:
    """The files an SQLite results database lives in (its journals and its log beside it)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        url = make_url(db_url)
    except ArgumentError:
        return []
    name = url.database if url.get_backend_name() == "sqlite" else None
    if not name or name == ":memory:" or name.startswith("file:"):
        return []
    db = Path(name)
    return [db, *(Path(f"{db}{s}") for s in ("-wal", "-shm", "-journal")), db.with_suffix(".log")]


def check_target(out: str, *, force: bool, protected: Sequence[Path] = ()) -> Path | None:
    """The file to write (None: stdout), or a UserInputError saying why not."""
    if out == "":
        raise UserInputError("--out: empty file name (give a file, or - for stdout)")
    if out == STDOUT:
        return None
    path = Path(out)
    for p in protected:
        if _same_file(path, p):
            raise UserInputError(
                f"--out {out}: that is the results database's file {p}; refusing to write "
                "over it (even with --force)"
            )
    if path.is_dir():
        raise UserInputError(f"--out {out}: is a folder; name a file in it")
    if path.exists() or path.is_symlink():
        if not path.is_file():
            raise UserInputError(
                f"--out {out}: exists and is not a regular file; refusing to replace it"
            )
        if not force:
            raise UserInputError(f"--out {out}: exists; add --force to replace it")
    if not path.parent.is_dir():
        raise UserInputError(f"--out {out}: the folder {path.parent} does not exist")
    return path


def _same_file(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)  # hard links, bind mounts
    except OSError:
        return False


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it over ``path``."""
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it 0600; an export is a normal file
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise UserInputError(f"--out {path}: writing failed: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_stdout(data: bytes, fmt: str) -> None:
    """The export on stdout; a binary format is not sent to a terminal."""
    if fmt == "parquet" and sys.stdout.isatty():
        raise UserInputError("--out -: parquet is binary; redirect stdout to a file or a pipe")
    sys.stdout.flush()
    try:
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
    except OSError as exc:
        _discard_stdout()
        raise UserInputError(f"--out -: writing to stdout failed: {exc.strerror or exc}") from None


def _discard_stdout() -> None:
    """After a failed write, point stdout at /dev/null so the interpreter's final flush of
    what is still buffered does not fail again at exit (Python's documented recipe)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
