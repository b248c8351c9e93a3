"""Units a reader can trust, figures that come out as asked, and ``results compare``.

Two short dry-run campaigns are really run on the simulated rig (``tentacle run``), each into
its own database, over a discrete search space so that the twin's true optimum is a maximum
over six settings this test evaluates itself with the twin (independent of the comparison's
own search). Independent truths: rad -> deg by ``x * 180 / pi`` written out here; pandas
reading the exported files; files' magic bytes and a PNG's IHDR header read with ``struct``;
a real pseudo-terminal of 40 and 80 columns for the table widths.
"""

from __future__ import annotations

import json
import math
import re
import struct
from pathlib import Path

import pandas as pd
import pytest

from tests.testing.campaign import campaign_yaml
from tests.testing.cli import on_terminal, run_tentacle

RATIOS = (0.8, 1.0, 1.2)
AMPLITUDES = (20.0, 30.0)
DEG_PER_RAD = 180.0 / math.pi  # the conversion, written out: no helper of the code under test
# The first test also runs the two campaigns (the module's fixture): on a loaded machine
# that alone can take minutes.
pytestmark = pytest.mark.timeout(900)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two campaigns (EI+ and random search), each in its own database."""
    folder = tmp_path_factory.mktemp("compare")
    dbs = {}
    for name, acquisition, seed in (("cmp-ei", "ei_plus", 3), ("cmp-random", "random", 4)):
        spec = folder / f"{name}.yaml"
        text = campaign_yaml(
            name=name,
            rig={"port": "sim://dragonskin?seed=2"},
            search_space={
                "frequency": {"values": [0.8, 1.0, 1.2], "unit": "ratio"},
                "amplitude_deg": {"values": [20, 30]},
            },
            objective={"metric": "tip_deflection", "direction": "maximize"},
            optimiser={
                "acquisition": acquisition,
                "initial_design": 2,
                "seed": seed,
                "exploration_ratio": None,
            },
            protocol={"measured_cycles": 3},
            budget={"max_trials": 5},
            failure_budget={"max_consecutive": 3, "max_total": 5, "retries": 1},
        )
        spec.write_text(text)
        db = folder / f"{name}.db"
        done = run_tentacle("run", str(spec), "--db", f"sqlite:///{db}", cwd=folder)
        assert done.returncode == 0, done.stderr
        dbs[name] = db
    return dbs


def show_json(db: Path, name: str) -> dict:
    done = run_tentacle("results", "show", name, "--db", str(db), "--json", cwd=db.parent)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def found(pattern: str, text: str) -> str:
    match = re.search(pattern, text)
    assert match is not None, (pattern, text)
    return match.group(1)


# ------------------------------------------------------------------ units


@pytest.mark.slow
def test_exported_columns_carry_their_units(runs: dict[str, Path], tmp_path: Path) -> None:
    db = runs["cmp-ei"]
    for suffix, read in ((".csv", pd.read_csv), (".parquet", pd.read_parquet)):
        out = tmp_path / f"t{suffix}"
        done = run_tentacle(
            "results", "export", "cmp-ei", "--out", str(out), "--db", str(db), cwd=tmp_path
        )
        assert done.returncode == 0, done.stderr
        columns = set(read(out).columns)
        assert {
            "frequency_hz",
            "amplitude_rad",
            "offset_rad",
            "tip_deflection_rad",
            "thrust_mean_n",
            "thrust_std_n",
            "truth_tip_deflection_rad",
            "truth_thrust_mean_n",
            "duration_seconds",
        } <= columns, suffix
        unitless = {"tip_deflection", "thrust_mean", "thrust_std", "amplitude_deg", "offset_deg"}
        assert not columns & unitless, suffix
        assert not {c for c in columns if c.startswith("truth_")} & {"truth_tip_deflection"}


@pytest.mark.slow
def test_tip_deflection_agrees_across_show_export_api_and_best(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    db = runs["cmp-ei"]
    doc = show_json(db, "cmp-ei")
    by_index = {t["index"]: t for t in doc["trials"] if t["status"] == "completed"}
    assert doc["units"]["tip_deflection_rad"] == "rad"
    csv = tmp_path / "t.csv"
    assert (
        run_tentacle(
            "results", "export", "cmp-ei", "--out", str(csv), "--db", str(db), cwd=tmp_path
        ).returncode
        == 0
    )
    exported = pd.read_csv(csv).set_index("index")
    from orchestrator import api

    frame = api.trials_dataframe("cmp-ei", db=f"sqlite:///{db}").set_index("index")
    for k, t in by_index.items():
        assert exported.loc[k, "tip_deflection_rad"] == pytest.approx(
            t["tip_deflection_rad"], rel=1e-12
        )
        assert frame.loc[k, "tip_deflection_rad"] == pytest.approx(
            t["tip_deflection_rad"], rel=1e-12
        )
        assert frame.loc[k, "amplitude_rad"] == pytest.approx(
            AMPLITUDES[AMPLITUDES.index(round(frame.loc[k, "amplitude_rad"] * DEG_PER_RAD))]
            / DEG_PER_RAD
        )
    best = run_tentacle("results", "best", "cmp-ei", "--db", str(db), cwd=tmp_path)
    assert best.returncode == 0, best.stderr
    line = " ".join(best.stdout.split())
    assert " rad" not in line  # one unit for angles on a human line: degrees
    index = int(found(r"at trial (\d+)", line))
    top = max(by_index.values(), key=lambda t: (t["tip_deflection_rad"], -t["index"]))
    assert index == top["index"]
    shown = float(found(r"tip deflection = ([0-9.]+) deg", line))
    assert shown == pytest.approx(top["tip_deflection_rad"] * DEG_PER_RAD, rel=5e-5)
    also = float(found(r"; TWI [0-9.]+, tip deflection ([0-9.]+) deg", line))
    assert also == pytest.approx(top["tip_deflection_rad"] * DEG_PER_RAD, rel=5e-4)


# ------------------------------------------------------------------ compare


def twin_true_optimum_deg() -> float:
    """The twin's noise-free tip deflection, maximised over the six settings, in degrees."""
    from drivers.sim.twin import Twin

    twin = Twin.from_preset("dragonskin")
    f0 = twin.params.f0_hz
    values = [
        twin.true_metrics(r * f0, a / DEG_PER_RAD, warmup_cycles=1, measured_cycles=3)[
            "tip_deflection"
        ]
        for r in RATIOS
        for a in AMPLITUDES
    ]
    return max(values) * DEG_PER_RAD


@pytest.mark.slow
def test_compare_two_dry_runs_from_two_databases(runs: dict[str, Path], tmp_path: Path) -> None:
    specs = [f"{runs[n]}:{n}" for n in ("cmp-ei", "cmp-random")]
    done = run_tentacle("results", "compare", *specs, "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["objective"] == {"metric": "tip_deflection", "direction": "maximize", "unit": "rad"}
    optimum_deg = twin_true_optimum_deg()
    for c, name in zip(doc["campaigns"], ("cmp-ei", "cmp-random"), strict=True):
        assert c["name"] == name and c["database"] == str(runs[name])
        shown = {t["index"]: t for t in show_json(runs[name], name)["trials"]}
        completed = sorted(k for k, t in shown.items() if t["status"] == "completed")
        assert [t["index"] for t in c["trials"]] == completed
        best, regret_deg = -math.inf, []
        for t in c["trials"]:
            value = shown[t["index"]]["tip_deflection_rad"]
            assert t["objective"] == pytest.approx(value, rel=1e-12)
            if value > best:
                best, best_truth = value, shown[t["index"]]["truth"]["tip_deflection_rad"]
            assert t["best_so_far"] == pytest.approx(best, rel=1e-12)  # the running maximum
            regret_deg.append(optimum_deg - best_truth * DEG_PER_RAD)
            assert t["regret"] * DEG_PER_RAD == pytest.approx(regret_deg[-1], abs=1e-6)
        so_far = [t["best_so_far"] for t in c["trials"]]
        assert so_far == sorted(so_far)  # monotone
        assert c["optimum"]["objective"] * DEG_PER_RAD == pytest.approx(optimum_deg, abs=1e-9)
        within = [
            t["trials_run"]
            for t, r in zip(c["trials"], regret_deg, strict=True)
            if r <= 0.02 * optimum_deg
        ]
        assert c["trials_to_within"] == (within[0] if within else None)
        assert c["best"]["index"] == max(
            completed, key=lambda k: (shown[k]["tip_deflection_rad"], -k)
        )
    table = run_tentacle("results", "compare", *specs, "--no-twin", cwd=tmp_path)
    assert table.returncode == 0, table.stderr
    assert "cmp-ei" in table.stdout and "cmp-random" in table.stdout and "…" not in table.stdout


@pytest.mark.slow
def test_compare_refuses_a_single_campaign_and_differing_objectives(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    one = run_tentacle("results", "compare", f"{runs['cmp-ei']}:cmp-ei", cwd=tmp_path)
    assert one.returncode == 2 and "at least two" in one.stderr
    missing = run_tentacle(
        "results", "compare", f"{runs['cmp-ei']}:cmp-ei", f"{runs['cmp-ei']}:nope", cwd=tmp_path
    )
    assert (
        missing.returncode == 2 and "nope" in missing.stderr and "Traceback" not in missing.stderr
    )


# ------------------------------------------------------------------ figure files


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


@pytest.mark.slow
def test_compare_plot_formats_and_sizes(runs: dict[str, Path], tmp_path: Path) -> None:
    specs = [f"{runs[n]}:{n}" for n in ("cmp-ei", "cmp-random")]
    for name, extra in (
        ("c.pdf", []),
        ("c.svg", []),
        ("c.png", ["--dpi", "100", "--width", "single"]),
    ):
        out = tmp_path / name
        done = run_tentacle(
            "results", "compare", *specs, "--no-twin", "--plot", str(out), *extra, cwd=tmp_path
        )
        assert done.returncode == 0, done.stderr
    assert (tmp_path / "c.pdf").read_bytes()[:5] == b"%PDF-"
    svg = (tmp_path / "c.svg").read_text()
    assert svg.startswith("<?xml") and "<svg" in svg[:1000]
    assert png_size(tmp_path / "c.png")[0] == 350  # 3.5 in at 100 dpi
    bad = run_tentacle(
        "results",
        "compare",
        *specs,
        "--plot",
        str(tmp_path / "c.pdf"),
        "--format",
        "png",
        cwd=tmp_path,
    )
    assert bad.returncode == 2 and "--format" in bad.stderr


@pytest.mark.slow
def test_results_plot_writes_svg_when_asked(runs: dict[str, Path], tmp_path: Path) -> None:
    db = runs["cmp-ei"]
    out = tmp_path / "svg"
    args = ("results", "plot", "cmp-ei", "--db", str(db), "--out", str(out))
    done = run_tentacle(*args, "--format", "svg", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    files = sorted(out.iterdir())
    assert {p.suffix for p in files} == {".svg"} and len(files) >= 3
    for p in files:
        text = p.read_text()
        assert text.startswith("<?xml") and "<svg" in text[:1000], p
    for bad in (["--width", "wide"], ["--dpi", "5"], ["--format", "jpg"]):
        done = run_tentacle(*args, *bad, cwd=tmp_path)
        assert done.returncode == 2 and "Traceback" not in done.stderr, bad


@pytest.mark.slow
def test_results_plot_png_has_the_asked_pixel_width(runs: dict[str, Path], tmp_path: Path) -> None:
    db = runs["cmp-ei"]
    out = tmp_path / "png"
    args = ("results", "plot", "cmp-ei", "--db", str(db), "--out", str(out))
    done = run_tentacle(*args, "--dpi", "120", "--width", "5", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert png_size(out / "fig5.png")[0] == 600  # 5 in at 120 dpi
    assert png_size(out / "posterior.png")[0] == 600


# ------------------------------------------------------------------ tables that fit


@pytest.mark.slow
@pytest.mark.parametrize("columns", [40, 80])
def test_show_never_cuts_a_number(runs: dict[str, Path], columns: int) -> None:
    db = runs["cmp-random"]
    _, shown = on_terminal(columns, "results", "show", "cmp-random", "--db", str(db), cwd=db.parent)
    assert "…" not in shown and "..." not in shown
    lines = shown.replace("\r", "").splitlines()
    assert max(len(line) for line in lines) <= columns, shown
    doc = show_json(db, "cmp-random")
    for t in doc["trials"]:
        # 4 significant digits, the frequency whole (never "1.…").
        assert f"{t['frequency_hz']:.4g}" in shown, (columns, t["frequency_hz"], shown)
        if t["tip_deflection_rad"] is not None:
            assert f"{t['tip_deflection_rad'] * DEG_PER_RAD:.4g}" in shown
    # The budget counts slots: 5 of 5 trials, whatever the number of attempts.
    assert "5 of 5 trials" in " ".join(shown.split())
