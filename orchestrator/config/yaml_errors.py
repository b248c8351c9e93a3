"""Where a campaign file says what, and what its validation errors mean in the user's words.

``marks_of(text)`` maps every field path to its line; ``describe_errors`` turns pydantic's
errors into ``file:line: dotted.path: expected ..., got ...`` lines, with the nearest known
key for a misspelt one and the bounds of a number out of range (read from the models).
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from orchestrator.config import yaml_bounds
from orchestrator.config.campaign import CampaignConfig
from orchestrator.plain_text import control_character

# ---------------------------------------------------------------------------- line marks


class Marks:
    """Line numbers (1-based) of every key and value in a YAML document, by field path."""

    def __init__(self) -> None:
        self.key_line: dict[tuple[str | int, ...], int] = {}
        self.value_line: dict[tuple[str | int, ...], int] = {}

    def line_for(self, path: Sequence[str | int]) -> int | None:
        p = tuple(path)
        while True:
            if p in self.key_line:
                return self.key_line[p]
            if p in self.value_line:
                return self.value_line[p]
            if not p:
                return None
            p = p[:-1]


def walk(node: yaml.Node, path: tuple[str | int, ...], marks: Marks) -> Iterator[tuple[int, str]]:
    """Record line marks; yield (line, message) for every duplicate key."""
    marks.value_line.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else str(key_node)
            line = key_node.start_mark.line + 1
            if key in seen:
                where = dotted((*path, key))
                yield line, f"{where}: duplicate key (first given on line {seen[key]})"
                continue
            seen[key] = line
            marks.key_line[(*path, key)] = line
            yield from walk(value_node, (*path, key), marks)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            yield from walk(item, (*path, i), marks)


def dotted(path: Sequence[str | int]) -> str:
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part == "[key]":  # pydantic's mark for "the key before, not its value"
            continue
        elif control_character(part) is not None:  # a key the user wrote: shown escaped
            out += f"[{part!r}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def marks_of(text: str) -> Marks:
    marks = Marks()
    node = yaml_bounds.compose(text)
    if node is not None:
        for _ in walk(node, (), marks):
            pass
    return marks


# ---------------------------------------------------------------------------- messages


def describe_errors(exc: ValidationError, marks: Marks, where: str) -> list[str]:
    out: list[tuple[int, str]] = []
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if isinstance(p, str | int))
        line = marks.line_for(loc) or 1
        out.append((line, f"{where}:{line}: {dotted(loc)}: {_explain(err, loc)}"))
    return [text for _, text in sorted(out, key=lambda item: item[0])]


def _explain(err: Mapping[str, Any], loc: tuple[str | int, ...]) -> str:
    kind = err["type"]
    got = err.get("input")
    if kind == "extra_forbidden":
        known = _known_keys(loc[:-1])
        hint = difflib.get_close_matches(str(loc[-1]), known, n=1, cutoff=0.5)
        suggestion = f"; did you mean {hint[0]!r}?" if hint else ""
        return f"unknown key{suggestion} (known keys: {', '.join(known)})"
    if kind == "missing":
        return "required field is missing"
    if kind == "literal_error":
        allowed = _field_literals(loc)
        hint = difflib.get_close_matches(str(got), allowed, n=1, cutoff=0.5) if allowed else []
        suggestion = f"; did you mean {hint[0]!r}?" if hint else ""
        return f"expected one of {', '.join(map(repr, allowed))}, got {got!r}{suggestion}"
    if kind == "value_error":
        return str(err["ctx"]["error"]) if "ctx" in err else err["msg"]
    expected = _expected(loc)
    if kind in {"model_type", "model_attributes_type", "dict_type"}:
        return f"expected a mapping of fields, got {_show(got)}"
    if kind == "list_type":
        return f"expected a list, got {_show(got)}"
    if kind == "string_pattern_mismatch" and loc == ("name",):
        return (
            f"expected letters, digits, '_', '-' or '.' (starting with a letter or digit), "
            f"got {_show(got)}"
        )
    if kind == "string_too_long":
        # The name goes into file names (tentacle-NAME.log) and onto every screen line.
        why = " (it becomes part of file names, which are limited to 255 bytes)"
        return (
            f"expected at most {err['ctx']['max_length']} characters"
            f"{why if loc == ('name',) else ''}, got {len(str(got))} characters"
        )
    if expected:
        return f"expected {expected}, got {_show(got)}"
    return f"{err['msg']}, got {_show(got)}"


def _show(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, str) and len(value) > 60:  # a message quotes, it does not reprint
        return f"{value[:40]!r}... ({len(value)} characters)"
    return repr(value)


def _field_at(loc: Sequence[str | int]) -> FieldInfo | None:
    """The pydantic FieldInfo for a path into CampaignConfig (list indices skipped)."""
    model: Any = CampaignConfig
    info: FieldInfo | None = None
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return None
        info = fields[part]
        model = _model_in(info.annotation)
    return info


def _model_in(annotation: Any) -> Any:
    """The BaseModel class inside an annotation like ``X | None`` or ``list[X]``."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def _known_keys(loc: Sequence[str | int]) -> list[str]:
    model: Any = CampaignConfig if not loc else None
    if loc:
        info = _field_at(loc)
        model = _model_in(info.annotation) if info is not None else None
    return list(model.model_fields) if model is not None else []


def _field_literals(loc: Sequence[str | int]) -> list[str]:
    info = _field_at(loc)
    if info is None:
        return []
    out: list[str] = []
    stack = [info.annotation]
    while stack:
        ann = stack.pop()
        if typing.get_origin(ann) is Literal:
            out += [str(a) for a in typing.get_args(ann)]
        else:
            stack += list(typing.get_args(ann))
    return out


def _non_none(annotation: Any) -> Any:
    """``X`` from ``X | None`` (the annotation itself otherwise)."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return annotation


def _split_annotated(annotation: Any) -> tuple[Any, list[Any]]:
    """(base type, constraint metadata) of ``Annotated[T, Field(...)]`` or a plain ``T``."""
    if typing.get_origin(annotation) is not Annotated:
        return annotation, []
    base, *extra = typing.get_args(annotation)
    meta: list[Any] = []
    for item in extra:
        meta += list(item.metadata) if isinstance(item, FieldInfo) else [item]
    return base, meta


def _expected(loc: Sequence[str | int]) -> str:
    """'a number between 0 and 10' etc., from the field's type and bounds."""
    info = _field_at(loc)
    if info is None:
        return ""
    kind = _non_none(info.annotation)
    meta = list(info.metadata)
    if isinstance(loc[-1], int):  # an item of a list field
        if typing.get_origin(kind) is not list:
            return ""
        kind, meta = _split_annotated(typing.get_args(kind)[0])
    lo = hi = None
    strict_lo = strict_hi = False
    min_length = None
    for m in meta:
        lo, strict_lo = _bound(m, lo, strict_lo)
        hi, strict_hi = _upper(m, hi, strict_hi)
        min_length = getattr(m, "min_length", None) or min_length
    if kind is bool:
        return "true or false"
    if kind is str:
        return "non-empty text" if min_length else "text"
    if kind is int:
        noun = "an integer"
    elif kind is float:
        noun = "a number"
    else:
        return ""
    low = None if lo is None else f"{'>' if strict_lo else '>='} {_num(lo)}"
    high = None if hi is None else f"{'<' if strict_hi else '<='} {_num(hi)}"
    if lo is not None and hi is not None:
        if not strict_lo and not strict_hi:
            return f"{noun} between {_num(lo)} and {_num(hi)}"
        return f"{noun} {low} and {high}"
    return " ".join(p for p in (noun, low or high) if p)


def _num(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _bound(m: Any, lo: float | None, strict: bool) -> tuple[float | None, bool]:
    if getattr(m, "gt", None) is not None:
        return float(m.gt), True
    if getattr(m, "ge", None) is not None:
        return float(m.ge), False
    return lo, strict


def _upper(m: Any, hi: float | None, strict: bool) -> tuple[float | None, bool]:
    if getattr(m, "lt", None) is not None:
        return float(m.lt), True
    if getattr(m, "le", None) is not None:
        return float(m.le), False
    return hi, strict
