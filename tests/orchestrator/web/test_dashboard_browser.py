"""The dashboard in a real browser: headless Chromium (Debian's chromium + chromium-driver,
installed by `make system-deps`) driven by selenium, watching a dry-run campaign live.

`tentacle run campaigns/dry-run.yaml` (the simulated rig) writes the database while
`tentacle serve` serves it; the test checks what a person would see: the campaign's name,
the trial count rising without a reload, the plots drawn, no JavaScript errors in the
console, a hostile campaign name shown as text. Screenshots go to $DASHBOARD_SCREENSHOTS
(docs/img/ when making the docs) or the test's temp folder.

Without chromium the test skips locally and FAILS in CI (a skipped browser test there would
hide a dashboard nobody has seen work).
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import tempfile
import time
import urllib.parse
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from orchestrator.store import Store
from tests.testing.cli import REPO, tentacle
from tests.testing.dashboard import serving, two_objective_db
from tests.testing.fronts import non_dominated

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
HOSTILE = "<script>alert(1)</script>"
DRY_RUN = REPO / "campaigns" / "dry-run.yaml"


def _require_browser() -> None:
    if CHROMIUM and CHROMEDRIVER:
        return
    message = "chromium and chromium-driver are needed (make system-deps installs them)"
    if os.environ.get("CI"):
        pytest.fail(f"CI: {message}")
    pytest.skip(message)


@pytest.fixture
def browser() -> Iterator[Any]:
    _require_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    # Chromium keeps unix sockets in its profile and under TMPDIR: a deep temp path would pass
    # the 108-byte socket-path limit and the browser would not start, so both stay short.
    short_tmp = tempfile.mkdtemp(prefix="tentacle-chromium-", dir="/tmp")
    profile = Path(short_tmp) / "profile"
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        f"--user-data-dir={profile}",
        "--window-size=1400,2400",
    ):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = Service(str(CHROMEDRIVER), env={**os.environ, "TMPDIR": short_tmp})
    driver = webdriver.Chrome(options=options, service=service)
    driver.set_page_load_timeout(60)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(short_tmp, ignore_errors=True)


def screenshots(tmp_path: Path) -> Path:
    folder = Path(os.environ.get("DASHBOARD_SCREENSHOTS") or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def completed_trials(db: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    except sqlite3.OperationalError:
        return 0
    try:
        return con.execute("SELECT count(*) FROM trials WHERE status = 'completed'").fetchone()[0]
    except sqlite3.OperationalError:
        return 0
    finally:
        con.close()


def fig5_marker_amplitudes(driver: Any) -> list[tuple[int, float, float, float]]:
    """(trial index, marker colour value, the scale's cmin, cmax) of every Fig. 5 marker."""
    script = (
        "const el = document.getElementById('plot-fig5');"
        "return el.data.filter((d) => d.customdata && Array.isArray(d.marker.color))"
        ".flatMap((d) => d.customdata.map((k, j) => [k, d.marker.color[j], d.marker.cmin,"
        " d.marker.cmax]));"
    )
    return [tuple(row) for row in driver.execute_script(script)]


def stored_amplitudes(db: Path) -> dict[int, float]:
    """Each completed trial's amplitude (deg), read with sqlite3."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        rows = con.execute(
            "SELECT \"index\", amplitude_deg FROM trials WHERE status = 'completed'"
        ).fetchall()
    finally:
        con.close()
    return dict(rows)


def assert_fig5_colours_are_the_stored_amplitudes(driver: Any, db: Path) -> None:
    """Each Fig. 5 marker is its own trial's stored amplitude on one scale spanning them (a
    colour per trial, never one per amplitude bin), with one labelled colour bar."""
    drawn, stored = fig5_marker_amplitudes(driver), stored_amplitudes(db)
    assert drawn and {k for k, *_ in drawn} <= set(stored)
    for k, colour, lo, hi in drawn:
        assert colour == pytest.approx(stored[k], rel=1e-12)
        assert lo <= colour <= hi
    bars = driver.execute_script(
        "return document.getElementById('plot-fig5').data"
        ".filter((d) => d.marker && d.marker.showscale)"
        ".map((d) => d.marker.colorbar.title.text);"
    )
    assert bars == ["amplitude A (deg)"]


def wait_until(predicate: Any, timeout: float, what: str) -> Any:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def severe_console(driver: Any) -> list[dict[str, Any]]:
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def assert_twin_series_is_the_twins_own_twi(driver: Any, db: Path) -> None:
    """The best-so-far plot's "twin" points: the rig's twin (the dry run is on
    sim://dragonskin) at each drawn trial's stored setting, its noise-free TWI computed here
    (250 Hz, 2 + 3 cycles, as docs/figures.md says the prediction is simulated)."""
    import math

    from drivers.sim.twin import Twin

    script = (
        "const t = document.getElementById('plot-best').data.find((d) => d.name === 'twin');"
        "return t ? [t.x, t.y] : null;"
    )
    drawn = driver.execute_script(script)
    assert drawn is not None and len(drawn[0]) >= 1
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        query = 'SELECT frequency_hz, amplitude_deg FROM trials WHERE "index" = ? AND status = ?'
        f_hz, a_deg = con.execute(query, (drawn[0][0], "completed")).fetchone()
    finally:
        con.close()
    twin = Twin.from_preset("dragonskin")
    want = twin.true_metrics(
        f_hz, math.radians(a_deg), warmup_cycles=2, measured_cycles=3, sample_rate_hz=250
    )["twi"]
    assert drawn[1][0] == pytest.approx(want, rel=1e-9)


def plotted(driver: Any, element_id: str) -> int:
    """How many traces plotly drew into the element (0 before it drew)."""
    script = (
        "const el = document.getElementById(arguments[0]);"
        "return el && el.data && el.querySelector('.main-svg') ? el.data.length : 0;"
    )
    return int(driver.execute_script(script, element_id))


def trial_count(driver: Any) -> int:
    text = driver.find_element("id", "trial-count").text
    return int(text) if text.isdigit() else 0


def test_a_dry_run_campaign_watched_live(browser: Any, tmp_path: Path) -> None:
    db = tmp_path / "live.db"
    run = tentacle(
        "run", str(DRY_RUN), "--db", f"sqlite:///{db}", cwd=tmp_path, stdout=subprocess.DEVNULL
    )
    shots = screenshots(tmp_path)
    try:
        wait_until(lambda: completed_trials(db) >= 2 or run.poll() is not None, 300, "2 trials")
        assert run.poll() is None, f"the campaign ended early: {run.stderr.read()}"  # type: ignore[union-attr]
        with Store.open(f"sqlite:///{db}") as store:  # a name no campaign file may have
            store.create_campaign(
                HOSTILE, "name: x\n# </pre><img src=x onerror=alert(2)>", "0", "t"
            )
        with serving(db) as srv:
            browser.get(srv.base + "/campaigns/dry-run")
            assert browser.find_element("tag name", "h1").text == "dry-run"
            first = wait_until(lambda: trial_count(browser), 30, "the trial count")
            browser.execute_script("window.notReloaded = true;")
            wait_until(lambda: plotted(browser, "plot-fig5"), 60, "Fig. 5 drawn")
            assert_fig5_colours_are_the_stored_amplitudes(browser, db)
            wait_until(lambda: plotted(browser, "plot-best"), 60, "best-so-far drawn")
            assert_twin_series_is_the_twins_own_twi(browser, db)
            # A new trial commits about every 10 s: the page shows it without a reload.
            later = wait_until(
                lambda: trial_count(browser) > first and trial_count(browser), 120, "a new trial"
            )
            assert browser.execute_script("return window.notReloaded === true;")
            assert later > first
            rows = browser.find_elements("css selector", "#trials tbody tr")
            assert len(rows) == later
            wait_until(lambda: plotted(browser, "plot-posterior"), 120, "the GP posterior drawn")
            names = browser.execute_script(
                "return document.getElementById('plot-posterior').data"
                ".filter((t) => t.showlegend).map((t) => t.name);"
            )
            assert names == ["best observed", "best by the model"]  # in the legend
            line = browser.find_element("id", "best-by-model").text
            assert line.startswith("best by the model: f = ") and "best observed: trial" in line
            browser.save_screenshot(str(shots / "dashboard-campaign.png"))
            assert severe_console(browser) == []

            browser.set_window_size(1400, 500)
            browser.get(srv.base + "/")
            wait_until(
                lambda: "dry-run" in browser.find_element("id", "campaigns").text, 30, "the list"
            )
            cells = browser.find_elements("css selector", "#campaigns tbody tr td:first-child")
            assert HOSTILE in [c.text for c in cells]  # shown as text, not run
            browser.save_screenshot(str(shots / "dashboard-list.png"))

            browser.set_window_size(1400, 2400)
            browser.get(srv.base + "/campaigns/dry-run/trials/1")
            for plot in ("plot-angle", "plot-pressure", "plot-load", "plot-q", "plot-cycle"):
                wait_until(lambda plot=plot: plotted(browser, plot), 60, f"{plot} drawn")
            assert plotted(browser, "plot-pressure") == 3
            browser.save_screenshot(str(shots / "dashboard-trial.png"))
            assert severe_console(browser) == []

            browser.get(srv.base + "/campaigns/" + urllib.parse.quote(HOSTILE, safe=""))
            assert browser.find_element("tag name", "h1").text == HOSTILE
            from selenium.common.exceptions import NoAlertPresentException

            with pytest.raises(NoAlertPresentException):
                browser.switch_to.alert.text  # noqa: B018 (the alert would have run)
            assert browser.find_elements("css selector", "img") == []
            wait_until(lambda: browser.find_element("id", "status").text, 30, "the status")
            assert severe_console(browser) == []
    finally:
        run.terminate()
        run.wait(timeout=120)


def test_a_two_objective_campaign_shows_its_front(browser: Any, tmp_path: Path) -> None:
    """The Pareto panel: the filled "Pareto front" points are the trials that no other
    feasible trial dominates (found here from the database), the hypervolume drawn after
    every completed trial, no JavaScript error."""
    db = two_objective_db(tmp_path)
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        stored = con.execute(
            'SELECT "index", twi, thrust_mean_n, tip_deflection_rad FROM trials '
            "WHERE status = 'completed' ORDER BY \"index\""
        ).fetchall()
    finally:
        con.close()
    import math

    from tests.testing.dashboard import PAIR_MAX_TIP_DEG

    feasible = [r for r in stored if math.degrees(r[3]) <= PAIR_MAX_TIP_DEG]
    y = np.array([[r[1], r[2]] for r in feasible])
    want = sorted(r[0] for r, on in zip(feasible, non_dominated(y), strict=True) if on)
    with serving(db) as srv:
        browser.get(srv.base + "/campaigns/pair")
        wait_until(lambda: plotted(browser, "plot-pareto"), 120, "the Pareto panel drawn")
        drawn = browser.execute_script(
            "const d = document.getElementById('plot-pareto').data;"
            "const f = d.find((t) => t.name === 'Pareto front');"
            "const h = d.find((t) => t.name === 'hypervolume');"
            "return [f.text, h.x];"
        )
        assert sorted(int(t.split()[1]) for t in drawn[0]) == want
        assert drawn[1] == [r[0] for r in stored]
        note = browser.find_element("id", "pareto-note").text
        assert note.startswith(f"{len(want)} of {len(stored)} completed trials on the front")
        section = browser.find_element("id", "pareto-section")
        section.screenshot(str(screenshots(tmp_path) / "dashboard-pareto.png"))
        assert severe_console(browser) == []
