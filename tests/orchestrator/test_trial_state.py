"""The trial lifecycle has one owner: orchestrator/trial_state.py.

Independent truths: docs/interfaces.md's table of moves (what a reader is told) must be the
code's table; and the source of orchestrator/ itself, parsed with ``ast``, must compare or
set no trial status by a string literal (each is a copy that drifts when a state changes).
"""

from __future__ import annotations

import ast
import re
import textwrap
from pathlib import Path

from orchestrator import trial_state
from orchestrator.trial_state import TRANSITIONS, TrialStatus

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "interfaces.md"
STATUS_VALUES = frozenset(s.value for s in TrialStatus)


def _doc_section() -> str:
    text = DOC.read_text(encoding="utf-8")
    start = text.index("## How a trial lives")
    end = text.index("\n## ", start + 1)
    return text[start:end]


def test_the_docs_table_of_moves_is_the_codes() -> None:
    rows = re.findall(r"^\| *([^|]+?) *\| *([^|]+?) *\|$", _doc_section(), re.MULTILINE)
    documented: dict[str | None, set[str]] = {}
    for source, targets in rows:
        if source in ("from", "---"):
            continue
        key = None if source == "(new)" else source
        documented[key] = set() if targets == "(nothing)" else set(targets.split(", "))
    code = {k: {s.value for s in v} for k, v in TRANSITIONS.items()}
    assert documented == code
    assert set(TRANSITIONS) == {None, *TrialStatus}  # every state has its row


def test_the_docs_diagram_is_the_docstrings() -> None:
    doc = re.search(r"```text\n(.*?)```", _doc_section(), re.DOTALL)
    assert doc is not None
    module = trial_state.__doc__ or ""
    drawn = module.split("::\n\n", 1)[1].split("\n\n", 1)[0]
    assert textwrap.dedent(drawn).strip() == textwrap.dedent(doc.group(1)).strip()


def _docstrings(tree: ast.AST) -> set[int]:
    owners = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, owners) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _is_status(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and node.value in STATUS_VALUES


def _status_set(node: ast.AST) -> bool:
    """A tuple/list/set literal of status strings only: a copy of one of the named sets."""
    elts = getattr(node, "elts", None)
    return (
        isinstance(node, ast.Tuple | ast.List | ast.Set)
        and bool(elts)
        and all(_is_status(e) for e in elts or ())
    )


SQL_STATUS = re.compile(r"status\s*(?:=|!=|<>|in\s*\()\s*'(\w+)'", re.IGNORECASE)


def status_literals(source: str) -> list[tuple[int, str]]:
    """(line, value) of every trial status written as a string literal where it means one:
    compared, a set of statuses, given as ``status=``, a ``status`` default, set on
    ``.status``, or inside SQL text (``status = 'running'``). Docstrings are prose."""
    tree = ast.parse(source)
    docs = _docstrings(tree)
    found: list[ast.AST] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for side in (node.left, *node.comparators):
                found += [side] if _is_status(side) else list(getattr(side, "elts", []))
        elif _status_set(node):
            found += node.elts  # type: ignore[attr-defined]
        elif isinstance(node, ast.keyword) and node.arg == "status":
            found.append(node.value)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(getattr(t, "attr", getattr(t, "id", None)) == "status" for t in targets):
                found.append(node.value)  # type: ignore[arg-type]
        elif isinstance(node, ast.arguments):
            named = [*node.posonlyargs, *node.args]
            pairs = zip(named[len(named) - len(node.defaults) :], node.defaults, strict=True)
            pairs_kw = zip(node.kwonlyargs, node.kw_defaults, strict=True)
            found += [d for a, d in (*pairs, *pairs_kw) if a.arg == "status" and d is not None]
    hits = [(n.lineno, n.value) for n in found if _is_status(n) and id(n) not in docs]  # type: ignore[attr-defined]
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            hits += [(node.lineno, v) for v in SQL_STATUS.findall(node.value) if v in STATUS_VALUES]
    return sorted(set(hits))


def test_the_scan_sees_each_kind_of_literal() -> None:
    source = textwrap.dedent(
        '''
        """A docstring may say 'running' and "completed"."""
        OPEN = ("running", "proposed")
        def f(t, status="running"):
            t.status = "failed"
            g(status="abandoned")
            q = "SELECT 1 FROM trials WHERE status = 'interrupted'"
            return t.status == "completed" or t.status in ("failed", other)
        event = "completed"  # an event's name, not a status: not flagged
        '''
    )
    assert status_literals(source) == [
        (3, "proposed"),
        (3, "running"),
        (4, "running"),
        (5, "failed"),
        (6, "abandoned"),
        (7, "interrupted"),
        (8, "completed"),
        (8, "failed"),
    ]


def test_no_trial_status_is_a_string_literal_outside_trial_state() -> None:
    package = ROOT / "orchestrator"
    found = []
    for path in sorted(package.rglob("*.py")):
        if path.name == "trial_state.py" or "migrations" in path.parts:
            continue
        for line, value in status_literals(path.read_text(encoding="utf-8")):
            found.append(f"{path.relative_to(ROOT)}:{line}: {value!r}")
    assert found == [], "use TrialStatus members or trial_state's sets:\n" + "\n".join(found)
