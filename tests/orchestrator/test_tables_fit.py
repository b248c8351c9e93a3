"""Tables that fit the terminal and numbers with a few significant digits.

Independent truths: Python's own ``format(x, ".4g")`` for what 4 significant digits are;
rich's console rendering at a fixed width (what a terminal of that width shows).
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest
from rich.console import Console

from orchestrator.console.number_format import num, plain
from orchestrator.console.table_fit import Column, chosen_columns, print_table
from tests.testing.campaign import campaign_yaml
from tests.testing.cli import on_terminal, run


def test_num_gives_significant_digits_not_float_noise() -> None:
    assert num(0.1 * 3.2) == "0.32"  # 0.32000000000000006
    assert num(4.050000000000001) == "4.05"
    assert num(1234.5678) == format(1234.5678, ".4g")
    assert num(None) == "-" and num(7) == "7" and num(True) == "True"
    assert plain([0.1 * 3.2, 1.5 * 3.2]) == "[0.32, 4.8]"
    assert plain(24.999999999999996) == "25"


def render(width: int, columns: list[Column], rows: list[list[str]]) -> tuple[str, list[str]]:
    out = io.StringIO()
    console = Console(file=out, width=width, color_system=None, highlight=False)
    left_out = print_table(console, "a title that is long enough to wrap", columns, rows)
    return out.getvalue(), left_out


COLUMNS = [
    Column("#", 0),
    Column("status", 0, "left"),
    Column("f (Hz)", 0),
    Column("tip deflection (deg)", 0),
    Column("thrust (N)", 1),
    Column("true tip deflection (deg)", 2),
    Column("phase", 3, "left"),
]
VALUES: list[tuple[int, str, float, float, float, float | None, str]] = [
    (0, "completed", 1.00123, 20.1437, 0.0329912, 20.12, "model")
]
VALUES += [(k, "failed", 3.2 * 0.1 * k, 12.5 * k, 0.0009776, None, "initial") for k in range(1, 9)]
ROWS = [[str(i), s, num(f), num(t), num(th), num(tt), ph] for i, s, f, t, th, tt, ph in VALUES]


@pytest.mark.parametrize("width", [40, 60, 80, 120, 200])
def test_a_table_never_cuts_a_number_and_never_overflows(width: int) -> None:
    text, left_out = render(width, COLUMNS, ROWS)
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= width
    for _i, _s, f, t, *_ in VALUES:
        assert format(f, ".4g") in text and format(t, ".4g") in text
    if left_out:
        assert "left out to fit" in " ".join(text.split())


def test_columns_are_dropped_by_priority_and_essentials_kept() -> None:
    keep = chosen_columns(COLUMNS, ROWS, 60)
    headers = [COLUMNS[i].header for i in keep]
    assert headers[:4] == ["#", "status", "f (Hz)", "tip deflection (deg)"]
    assert "true tip deflection (deg)" not in headers  # priority 2 goes before priority 1
    assert chosen_columns(COLUMNS, ROWS, 400) == list(range(len(COLUMNS)))


def test_too_narrow_for_the_essentials_prints_one_wrapped_line_per_row() -> None:
    text, _ = render(30, COLUMNS, ROWS)
    flat = " ".join(text.split())
    assert "┃" not in text and "│" not in text  # no table at all
    assert "# 0; status completed; f (Hz) 1.001; tip deflection (deg) 20.14" in flat
    assert max(len(line) for line in text.splitlines()) <= 30
    assert re.search(r"\d…", text) is None


def test_check_prints_short_floats(capsys: pytest.CaptureFixture[str]) -> None:
    from pathlib import Path

    from tests.testing.cli import run

    campaign = Path(__file__).resolve().parents[2] / "campaigns" / "dry-run.yaml"
    code, _, err = run(capsys, "check", str(campaign))
    assert code == 0, err
    # f/f0 0.1 and 1.5 at f0 = 3.2 Hz: 0.32 and 4.8 Hz, not 0.32000000000000006.
    assert "frequency_hz: [0.32, 4.8]" in err
    assert re.search(r"\d\.\d{8,}", err) is None, err


@pytest.mark.parametrize("width", [40, 80])
def test_the_workers_table_fits_without_cutting_a_cell(width: int) -> None:
    """`results list`'s workers used to be a plain rich table that cut the rig URL and the
    heartbeat to `sim://dragonski…` and `2026-12-22T14:…` at 80 columns."""
    from orchestrator.reports.tables import print_workers

    workers = [
        {
            "name": name,
            "rig": f"sim://dragonskin?seed={seed}&realtime=1",
            "state": state,
            "last_heartbeat": "2026-12-22T14:10:16.123456",
            "running_trial": trial,
        }
        for name, seed, state, trial in (("tank-a", 1, "live", 7), ("tank-b", 2, "stale", None))
    ]
    out = io.StringIO()
    console = Console(file=out, width=width, color_system=None, highlight=False)
    print_workers(console, [{"name": "two-tanks", "workers": workers}])
    text = out.getvalue()
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= width
    for needed in ("tank-a", "tank-b", "live", "stale"):
        assert needed in text
    if width >= 80:
        assert "2026-12-22T14:10:16" in text


def _campaign_with_abandoned_trials(path: Path) -> None:
    """One campaign: 2 completed, 1 failed and 3 abandoned attempts (distinct counts)."""
    from orchestrator.store import Store

    campaign = campaign_yaml(
        bare=True,
        name="outcomes",
        rig={"port": "sim://dragonskin?seed=1"},
        search_space={"frequency": {"min": 1.0, "max": 3.0}, "amplitude_deg": {"values": [10, 20]}},
    )
    outcomes = ["completed", "completed", "failed", "abandoned", "abandoned", "abandoned"]
    with Store.open(f"sqlite:///{path}") as store:
        cid = store.create_campaign("outcomes", campaign, "c" * 64, "0.1.0").id
        for i, status in enumerate(outcomes):
            tid = store.begin_trial(cid, i, 1.0 + 0.1 * i, 10.0, None, None)
            reason = None if status == "completed" else "refused by the rig's safety limits"
            store.finish_trial(tid, status, reason=reason)


@pytest.mark.parametrize("width", [40, 80])
def test_results_list_counts_abandoned_trials(
    width: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "results.db"
    _campaign_with_abandoned_trials(db)
    code, out, err = run(capsys, "results", "list", "--db", str(db), "--json")
    assert code == 0, err
    (row,) = json.loads(out)["campaigns"]
    assert row["trials_by_status"] == {"abandoned": 3, "completed": 2, "failed": 1}

    code, shown = on_terminal(width, "results", "list", "--db", str(db))
    assert code == 0, shown
    text = shown.replace("\r", "")
    assert max(len(line) for line in text.splitlines()) <= width
    if width >= 80:  # room for the counts: each under its own header
        lines = text.splitlines()
        header = next(line for line in lines if line.startswith("┃") and "abandoned" in line)
        cells = next(line for line in lines if line.startswith("│") and "outcomes" in line)
        headers = [h.strip() for h in header.strip("┃").split("┃")]
        values = [c.strip() for c in cells.strip("│").split("│")]
        by_header = dict(zip(headers, values, strict=True))
        assert (by_header["completed"], by_header["failed"], by_header["abandoned"]) == (
            "2",
            "1",
            "3",
        )
    else:  # whole columns left out, and named in the caption
        flat = " ".join(text.split())
        assert "abandoned" in flat[flat.index("left out to fit 40 columns") :]
