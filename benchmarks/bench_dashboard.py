"""The dashboard (`tentacle serve`): page speed on a big campaign, and that it never slows the
campaign writing the database.

- a 3,000-trial campaign: the campaign page and its JSON served (goal < 1 s), and rendered
  in headless Chromium until the trials table holds every row and the plots are drawn
  (goal < 2 s); the GP posterior (refitted on a subset, drawn when ready) is timed apart;
- trial commit latency (``Store.finish_trial`` of a 30 s, 1 kHz trial with its blobs) with
  the dashboard idle and with 8 clients polling it as fast as they can.

Run: ``.venv/bin/python -m benchmarks.bench_dashboard`` (needs chromium + chromium-driver for
the render row; without them that row says so).
"""

from __future__ import annotations

import datetime as dt
import http.client
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._table import print_table
from benchmarks.bench_results import _recording
from orchestrator.store import Store
from orchestrator.store.models import Trial
from orchestrator.web.figures import POSTERIOR_MAX_TRIALS
from tests.testing.cli import REPO
from tests.testing.dashboard import serving

N_TRIALS = 3000
TABLE_ROWS = 500  # the page draws this many rows until asked for all
GOAL_SERVE_S = 1.0
GOAL_RENDER_S = 2.0
COMMITS = 16  # trial commits timed per case


def big_campaign(db: Path, n: int = N_TRIALS) -> None:
    """A finished campaign of ``n`` completed trials (rows only: the page reads no blobs)."""
    text = (
        (REPO / "campaigns" / "dry-run.yaml")
        .read_text()
        .replace("max_trials: 16", f"max_trials: {n}")
    )
    text = text.replace("name: dry-run", "name: big")
    rng = np.random.default_rng(0)
    with Store.open(f"sqlite:///{db}") as store:
        c = store.create_campaign("big", text, "0" * 64, "bench")
        store.set_campaign_status(c.id, "completed", f"budget reached: {n} trials")
        t0 = dt.datetime(2026, 12, 1, 22, 0)
        with store.writing() as s:  # one bulk transaction: 3,000 fsyncs would take minutes
            for i in range(n):
                f = float(rng.uniform(0.32, 4.8))
                a = float(rng.choice([10.0, 20.0, 30.0]))
                twi = float(np.exp(-((f / 3.2 - 1.0) ** 2) / 0.1) * (0.5 + a / 60))
                s.add(
                    Trial(
                        campaign_id=c.id, index=i, attempt=1, status="completed",
                        frequency_hz=f, amplitude_deg=a, ratio=f / 3.2, offset_deg=0.0,
                        objective=twi, twi=twi, tip_deflection_rad=a / 100,
                        thrust_mean_n=0.01 * f, thrust_std_n=0.001,
                        started_at=t0 + dt.timedelta(seconds=30 * i),
                        finished_at=t0 + dt.timedelta(seconds=30 * i + 25),
                        duration_seconds=25.0, wall_seconds=25.0,
                        proposal_phase="model", quality_valid=True,
                    )
                )  # fmt: skip


def timed_get(port: int, path: str) -> float:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=300)
    t0 = time.perf_counter()
    conn.request("GET", path)
    response = conn.getresponse()
    response.read()
    elapsed = time.perf_counter() - t0
    conn.close()
    assert response.status == 200, (path, response.status)
    return elapsed


def after_a_commit(db: Path, port: int, repeat: int = 3) -> list[float]:
    """Seconds for the trials document right after a trial was committed (cache invalid)."""
    out = []
    with Store.open(f"sqlite:///{db}") as store:
        c = store.get_campaign("big")
        assert c is not None
        for k in range(repeat):
            tid = store.begin_trial(c.id, N_TRIALS + k, 3.2, 20.0, 1.0, {"phase": "model"})
            store.mark_trial(tid, "interrupted", "bench")
            out.append(timed_get(port, "/api/campaigns/big/trials"))
    return out


def served_rows(port: int, db: Path) -> list[list[Any]]:
    rows = []
    for path in (
        "/campaigns/big",
        "/api/campaigns/big/trials",
        "/api/campaigns/big/figures",
        "/api/campaigns/big/state",
        "/api/campaigns",
    ):
        cold = timed_get(port, path)  # first call: imports, campaign file parse, trials read
        times = [timed_get(port, path) for _ in range(5)]
        best = min(times)
        rows.append([f"served {path} (first)", cold, cold, _verdict(cold, GOAL_SERVE_S)])
        again = [f"served {path} (again)", best, statistics.median(times)]
        rows.append([*again, _verdict(best, GOAL_SERVE_S)])
    fresh = after_a_commit(db, port)
    label = "served /api/campaigns/big/trials (after a commit)"
    rows.append([label, min(fresh), statistics.median(fresh), _verdict(min(fresh), GOAL_SERVE_S)])
    first = timed_get(port, "/api/campaigns/big/posterior")
    cached = min(timed_get(port, "/api/campaigns/big/posterior") for _ in range(3))
    label = f"GP posterior, first fit (on {POSTERIOR_MAX_TRIALS} of the trials)"
    rows.append([label, first, first, "async"])
    rows.append(["GP posterior, cached", cached, cached, ""])
    return rows


def _verdict(seconds: float, goal: float) -> str:
    return f"{'ok' if seconds < goal else 'OVER'} (< {goal:g} s)"


def render_rows(base: str, profile: Path) -> list[list[Any]]:
    chromium, driver_path = shutil.which("chromium"), shutil.which("chromedriver")
    if not (chromium and driver_path):
        return [["rendered in Chromium", "-", "-", "chromium not installed"]]
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
                 "--window-size=1400,1000"):  # fmt: skip
        options.add_argument(flag)
    driver = webdriver.Chrome(options=options, service=Service(driver_path))
    done = (
        "const d = window.tentacleDashboard; const rows = document.querySelectorAll("
        "'#trials tbody tr').length; const fig = document.getElementById('plot-fig5');"
        "return d && d.renders > 0 && rows === arguments[0] && fig.data ? performance.now() : null;"
    )
    post = (
        "const p = document.getElementById('plot-posterior');"
        "return p.data ? performance.now() : null;"
    )
    renders, posts, loaded, drawn = [], [], [], []
    try:
        for _ in range(3):
            driver.get(base + "/campaigns/big")
            renders.append(_poll(driver, done, TABLE_ROWS) / 1000)
            posts.append(_poll(driver, post) / 1000)
            split = driver.execute_script(
                "const t = window.tentacleDashboard.timings;"
                "t.loaded = performance.getEntriesByType('navigation')[0].domContentLoadedEventEnd;"
                "return t;"
            )
            loaded.append(split["loaded"] / 1000)
            drawn.append((split["fetch"] + split["table"] + split["plots"]) / 1000)
    finally:
        driver.quit()
    best, typical = min(renders), statistics.median(renders)
    return [
        ["rendered: table (first 500 rows) + plots", best, typical, _verdict(best, GOAL_RENDER_S)],
        ["  of which: page + plotly.js loaded", min(loaded), statistics.median(loaded), ""],
        ["  of which: data fetched, table + plots drawn", min(drawn), statistics.median(drawn), ""],
        ["rendered: GP posterior drawn", min(posts), statistics.median(posts), "after the page"],
    ]


def _poll(driver: Any, script: str, *args: Any) -> float:
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end:
        value = driver.execute_script(script, *args)
        if value is not None:
            return float(value)
        time.sleep(0.02)
    raise RuntimeError("the page never finished")


DB_PATHS = ("/api/campaigns/big/state", "/api/campaigns/writer/trials", "/api/campaigns")
NO_DB_PATHS = ("/static/dashboard.css",)  # the control: the same CPU load, no database


def commit_latencies(
    db: Path, n: int, port: int | None, paths: tuple[str, ...] = DB_PATHS
) -> list[float]:
    """Seconds per ``finish_trial`` of a 30 s trial at 1 kHz, optionally under polling."""
    stop = threading.Event()

    def hammer() -> None:
        i = 0
        while not stop.is_set():
            timed_get(port, paths[i % len(paths)])  # type: ignore[arg-type]
            i += 1

    threads = [threading.Thread(target=hammer, daemon=True) for _ in range(8 if port else 0)]
    for t in threads:
        t.start()
    out = []
    try:
        with Store.open(f"sqlite:///{db}") as store:
            c = store.get_campaign("writer") or store.create_campaign("writer", "x", "0" * 64, "b")
            start = len(store.trials(c.id))
            for k in range(n):
                rec = _recording(30.0, 1000.0, k)
                tid = store.begin_trial(c.id, start + k, 3.2, 20.0, 1.0, {"phase": "model"})
                t0 = time.perf_counter()
                store.finish_trial(tid, "completed", recording=rec, objective=0.5)
                out.append(time.perf_counter() - t0)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=60)
    return out


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "big.db"
        big_campaign(db)
        idle = commit_latencies(db, COMMITS, None)
        with serving(db) as srv:
            rows = served_rows(srv.port, db)
            rows += render_rows(srv.base, Path(tmp) / "profile")
            polled = commit_latencies(db, COMMITS, srv.port)
            control = commit_latencies(db, COMMITS, srv.port, NO_DB_PATHS)
        print_table(
            f"Dashboard on a {N_TRIALS:,}-trial campaign (seconds)",
            ["what", "best", "median", "goal"],
            rows,
        )
        print_table(
            "Trial commit latency (finish_trial, 30 s at 1 kHz with blobs), seconds",
            ["dashboard", "median", "p90", "max", "commits"],
            [
                _spread("not running", idle),
                _spread("8 clients polling the API flat out", polled),
                _spread("8 clients fetching a static file (no database)", control),
            ],
        )


def _spread(label: str, values: list[float]) -> list[Any]:
    p90 = float(np.quantile(values, 0.9))
    return [label, statistics.median(values), p90, max(values), len(values)]


if __name__ == "__main__":
    main()
