"""Package boundaries, import cycles and torch-free command paths, checked on the real
import graph (read from the source with ``ast``)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "botorch", "gpytorch", "cv2", "matplotlib", "scipy.signal")
# scipy.signal (1.4 s) is the simulated rig's (its sensors' filters): a command that runs
# sim:// may load it, one that only reads a file or a database may not.
SIMULATES = ("rig-calibrate", "sim-serve")
PACKAGES = ("orchestrator", "drivers", "estimators")


def _imported_top_packages(package: str, *, outside: str | None = None) -> set[str]:
    """Every top-level package named in an import statement anywhere under ``package``
    (a module-level or a lazy one), leaving out the subpackage ``outside`` if given."""
    names: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        if outside is not None and path.is_relative_to(ROOT / package / outside):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_drivers_never_import_orchestrator() -> None:
    assert "orchestrator" not in _imported_top_packages("drivers")


def test_estimators_import_neither_orchestrator_nor_drivers() -> None:
    imported = _imported_top_packages("estimators")
    assert "orchestrator" not in imported
    assert "drivers" not in imported


def test_only_drivers_sim_imports_estimators() -> None:
    # The simulator scores its own ground truth with the estimators' shape fits and metrics;
    # the driver of a real rig (rig, protocol, recording, calibration, ...) needs none of it.
    assert "estimators" not in _imported_top_packages("drivers", outside="sim")


def _heavy_modules_after(argv: list[str], cwd: Path) -> tuple[int, list[str]]:
    """Run the CLI in a fresh interpreter; the heavy packages loaded by the time it exits."""
    code = (
        "import sys, atexit\n"
        f"atexit.register(lambda: print('HEAVY=' + ','.join(m for m in {HEAVY!r} "
        "if m in sys.modules)))\n"
        "from orchestrator.cli import main\n"
        f"main({argv!r})\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("HEAVY="))
    return proc.returncode, [m for m in line.removeprefix("HEAVY=").split(",") if m]


@pytest.mark.parametrize(
    "argv",
    [
        ["check", str(ROOT / "campaigns" / "dry-run.yaml"), "--json"],
        ["results", "list", "--db", "results.db", "--json"],
        ["twin", "--help"],
        ["enqueue", "lab", "--frequency", "2", "--amplitude-deg", "20", "--db", "results.db"],
        ["approve", "lab", "--db", "results.db"],
        ["rig", "calibrate", "sim://dragonskin?seed=1", "--step", "servo", "--yes", "--json"],
        ["sim", "serve", "sim://dragonskin", "--link", "tty-rig"],
    ],
    ids=["check", "results-list", "twin-help", "enqueue", "approve", "rig-calibrate", "sim-serve"],
)
def test_light_commands_do_not_import_torch(
    argv: list[str], tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    rc, heavy = _heavy_modules_after(argv, tmp_path)
    # results list on a missing database is a user error (2); the others succeed.
    assert rc in (0, 2)
    if request.node.callspec.id in SIMULATES:
        heavy = [m for m in heavy if m != "scipy.signal"]
    assert heavy == []


def test_results_best_imports_torch_only_with_model(tmp_path: Path) -> None:
    from orchestrator.store import Store

    yaml = (
        "name: c\ntentacle: {material: dragonskin}\nrig: {port: /dev/ttyACM0}\n"
        "search_space: {frequency: {min: 1, max: 4}, amplitude_deg: {min: 5, max: 30}}\n"
    )
    with Store.open(f"sqlite:///{tmp_path / 'results.db'}") as store:
        c = store.create_campaign("c", yaml, "c" * 64, "t")
        for i, (f, a, twi) in enumerate([(1.0, 10.0, 0.3), (2.0, 20.0, 0.5), (3.0, 25.0, 0.4)]):
            tid = store.begin_trial(c.id, i, f, a, f / 3.2, None)
            store.finish_trial(tid, "completed", scores={"twi": twi}, objective=twi)
    assert _heavy_modules_after(["results", "best", "c", "--json"], tmp_path) == (0, [])
    rc, heavy = _heavy_modules_after(["results", "best", "c", "--json", "--model"], tmp_path)
    assert rc == 0 and "torch" in heavy


# ------------------------------------------------------------------------- import cycles


def _modules() -> dict[str, Path]:
    """Dotted module name -> source file, for every module of the three packages."""
    found: dict[str, Path] = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _imported_names(name: str, path: Path) -> set[str]:
    """The dotted names every import statement of the module asks for. ALL of them count:
    module level, inside a function (lazy) and under ``if TYPE_CHECKING`` alike, since each
    ties the two modules together; ``from a import b`` asks for ``a.b`` (a submodule if
    there is one, else a name of ``a``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: up from this module's package
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def _import_graph() -> dict[str, set[str]]:
    """module -> the modules of the three packages it imports (each name resolved to the
    longest module it names: ``orchestrator.store.Store`` is ``orchestrator.store``). The
    parent packages run on the way (``orchestrator/store/__init__.py`` for
    ``orchestrator.store.leases``) are not edges: they load their submodules lazily."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for wanted in _imported_names(name, path):
            while wanted and wanted not in modules:
                wanted = wanted.rpartition(".")[0]
            if wanted and wanted != name:
                targets.add(wanted)
        graph[name] = targets
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while (member := stack.pop()) != node:
                component.append(member)
            component.append(node)
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_cycle_finder_finds_a_known_cycle() -> None:
    # a -> b -> c -> a is one cycle; d -> a hangs off it; e stands alone.
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_import_cycles() -> None:
    graph = _import_graph()
    described = [
        " <-> ".join(cycle)
        + " ("
        + "; ".join(f"{a} -> {b}" for a in cycle for b in sorted(graph[a] & set(cycle)))
        + ")"
        for cycle in _cycles(graph)
    ]
    assert described == [], "import cycles:\n" + "\n".join(described)


# ---------------------------------------------------------------------- the store's edges


def test_store_neither_prints_nor_imports_the_cli() -> None:
    # The persistence package returns data; tables, consoles and commands live above it.
    forbidden = (
        "rich",
        "typer",
        "orchestrator.cli",
        "orchestrator.commands",
        "orchestrator.console.display",
        "orchestrator.console.terminal",
        "orchestrator.console.table_fit",
        "orchestrator.reports.tables",
    )
    offenders = set()
    for name, path in _modules().items():
        if not (name + ".").startswith("orchestrator.store."):
            continue
        for wanted in _imported_names(name, path):
            if any(wanted == f or wanted.startswith(f + ".") for f in forbidden):
                offenders.add(f"{name} imports {wanted}")
    assert sorted(offenders) == []


def _private_store_calls(source: str) -> list[str]:
    """``store._x`` / ``self.store._x`` / ``run_store._x``: a private attribute of a Store
    reached into (dunders aside), as ``line: expression``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Attribute) or not node.attr.startswith("_"):
            continue
        owner = node.value
        owner_name = getattr(owner, "id", None) or getattr(owner, "attr", "")
        if not node.attr.startswith("__") and (
            owner_name == "store" or owner_name.endswith("_store")
        ):
            found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def test_private_store_call_finder() -> None:
    source = "with self.store._reading() as s:\n    store._writing(); store.writing(); x._y\n"
    assert sorted(_private_store_calls(source)) == ["1: self.store._reading", "2: store._writing"]


def test_nothing_outside_the_store_calls_its_private_methods() -> None:
    # The transaction API (reading(), writing()) is public; the tests' own scaffolding (a raw
    # engine to damage a database on purpose) is left out of the scan.
    outside = [
        path
        for top in (*PACKAGES, "benchmarks")
        for path in sorted((ROOT / top).rglob("*.py"))
        if not path.is_relative_to(ROOT / "orchestrator" / "store")
    ]
    calls = [
        f"{path.relative_to(ROOT)}:{call}"
        for path in outside
        for call in _private_store_calls(path.read_text(encoding="utf-8"))
    ]
    assert calls == []


def test_every_package_says_what_it_owns() -> None:
    """Each package's docstring is its job description: none may be missing or empty."""
    silent = [
        str(init.relative_to(ROOT))
        for package in PACKAGES
        for init in (ROOT / package).rglob("__init__.py")
        if not (ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or "").strip()
    ]
    assert silent == []


def test_the_layout_table_names_every_orchestrator_subpackage() -> None:
    """docs/interfaces.md "Where things live" lists exactly the subpackages on disk."""
    text = (ROOT / "docs" / "interfaces.md").read_text(encoding="utf-8")
    section = text.split("## Where things live in `orchestrator/`", 1)[1].split("\n## ", 1)[0]
    listed = {
        line.split("`")[1].rstrip("/")
        for line in section.splitlines()
        if line.startswith("| `") and line.split("`")[1].endswith("/")
    }
    on_disk = {
        p.parent.name
        for p in (ROOT / "orchestrator").glob("*/__init__.py")
        if p.parent.name != "migrations"
    }
    assert listed == on_disk
