"""`tentacle serve`'s doors against a real server: which Host names it answers, what it
does with path numbers no trial can have, and a port another socket already holds.

Independent truths: plain `http.client` requests with a scripted Host header, Python's
sqlite3 reading the database, a real socket holding the port, the exit status and stderr
of the real `tentacle serve` process; for the units, the radians stored in the database
converted with 180/pi here and Python's HTML parser reading the served pages.
"""

from __future__ import annotations

import html.parser
import math
import re
import socket
import sqlite3
from pathlib import Path

import pytest

from tests.testing.cli import run_tentacle
from tests.testing.dashboard import serving, token_in, write_campaign


@pytest.fixture(scope="module")
def tip_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 3-trial campaign `tip` whose objective is the tip deflection (rad)."""
    folder = tmp_path_factory.mktemp("doors")
    path = write_campaign(folder, name="tip", trials=3)
    path.write_text(path.read_text().replace("metric: twi", "metric: tip_deflection"))
    done = run_tentacle("run", str(path), cwd=folder)
    assert done.returncode == 0, done.stderr[-3000:]
    return folder / "r.db"


def test_only_the_names_it_is_served_as_are_answered(tip_db: Path) -> None:
    """A page on evil.example rebinding its name to 127.0.0.1 sends `Host: evil.example`."""
    with serving(tip_db, "--allowed-host", "labpc.lab.example") as srv:
        port = srv.port
        for host in ("evil.example", f"evil.example:{port}", "127.0.0.1.evil.example", "x"):
            for path in ("/", "/api/campaigns", "/api/campaigns/tip/trials/1"):
                status, _, body = srv.get(path, {"Host": host})
                assert status == 400, (host, path)
                assert b"tip" not in body
        allowed = [f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}", "localhost:9000"]
        allowed += [f"labpc.lab.example:{port}", f"LABPC.lab.example:{port}"]
        for host in allowed:
            assert srv.get("/api/campaigns", {"Host": host})[0] == 200, host


def test_on_every_interface_it_answers_as_this_pc_and_refuses_other_names(tip_db: Path) -> None:
    """Bound to 0.0.0.0 the token is required, and the Host check holds even with it."""
    with serving(tip_db, "--host", "0.0.0.0") as srv:
        auth = {"Authorization": f"Bearer {token_in(srv.banner)}"}
        own = socket.gethostname()
        for host in (f"{own}:{srv.port}", f"127.0.0.1:{srv.port}", f"localhost:{srv.port}"):
            assert srv.get("/api/campaigns", {**auth, "Host": host})[0] == 200, host
        assert srv.get("/api/campaigns", {**auth, "Host": "evil.example"})[0] == 400


def test_an_allowed_host_that_is_no_host_name_is_refused(tmp_path: Path, tip_db: Path) -> None:
    for bad in ("lab pc", "labpc:8050", "http://labpc", "*", "a.*.example"):
        done = run_tentacle("serve", "--db", str(tip_db), "--allowed-host", bad, cwd=tmp_path)
        assert done.returncode == 2, (bad, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --allowed-host"), done.stderr
        assert done.stdout == ""  # no URL printed


# Every path number of the dashboard, beyond what a column holds (2**64, 2**63, 2**31),
# negative, not a number, and a NUL in a campaign name.
NO_TRIAL_PATHS = [
    "/campaigns/tip/trials/18446744073709551616",
    "/api/campaigns/tip/trials/18446744073709551616",
    "/api/campaigns/tip/trials/9223372036854775808/traces",
    "/api/campaigns/tip/trials/2147483648",
    "/api/campaigns/tip/trials/" + "9" * 400,
    "/api/campaigns/tip/trials/1?attempt=18446744073709551616",
    "/campaigns/tip/trials/1?attempt=-18446744073709551616",
    "/api/campaigns/tip/trials/-1",
    "/api/campaigns/tip/trials/abc",
    "/campaigns/tip/trials/1.5",
    "/api/campaigns/tip%00/trials",
]


def test_a_path_number_no_trial_can_have_is_404(tip_db: Path) -> None:
    with serving(tip_db) as srv:
        for path in NO_TRIAL_PATHS:
            status, _, body = srv.get(path)
            assert status == 404, (path, status, body[:300])
            assert b"Traceback" not in body
        assert srv.get("/api/campaigns/tip/trials/1")[0] == 200  # and the server lives on


def test_a_bad_attempt_is_400(tip_db: Path) -> None:
    with serving(tip_db) as srv:
        assert srv.get("/api/campaigns/tip/trials/1?attempt=x")[0] == 400


def test_a_busy_port_is_one_error_line_and_no_url(tip_db: Path, tmp_path: Path) -> None:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        done = run_tentacle("serve", "--db", str(tip_db), "--port", str(port), cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stdout == ""  # the URL is not printed: it would lead to the other server
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("error: ") and f"port {port} on 127.0.0.1 is in use" in lines[0]


class Cells(html.parser.HTMLParser):
    """The text of every element with an id, and of every <dt>, as a browser shows it."""

    def __init__(self) -> None:
        super().__init__()
        self.by_id: dict[str, str] = {}
        self.dts: list[str] = []
        self._open: list[tuple[str, str | None]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._open.append((tag, dict(attrs).get("id")))
        if tag == "dt":
            self.dts.append("")

    def handle_endtag(self, tag: str) -> None:
        if self._open:
            self._open.pop()

    def handle_data(self, data: str) -> None:
        for _, ident in self._open:
            if ident is not None:
                self.by_id[ident] = self.by_id.get(ident, "") + data
        if self._open and self._open[-1][0] == "dt":
            self.dts[-1] += data


def cells(body: bytes) -> Cells:
    parser = Cells()
    parser.feed(body.decode())
    return parser


def test_the_objective_is_shown_in_degrees_with_its_label(tip_db: Path) -> None:
    con = sqlite3.connect(f"file:{tip_db}?mode=ro", uri=True)
    rows = con.execute(
        'SELECT "index", objective FROM trials WHERE status = \'completed\' ORDER BY "index"'
    ).fetchall()
    con.close()
    degrees = [rad * 180.0 / math.pi for _, rad in rows]
    assert max(degrees) > 5.0  # a real deflection: radians and degrees cannot be confused
    with serving(tip_db) as srv:
        figs = srv.json("/api/campaigns/tip/figures")
        listing = srv.json("/api/campaigns")
        page = cells(srv.get("/campaigns/tip")[2])
        trial_page = srv.get(f"/campaigns/tip/trials/{rows[1][0]}")[2].decode()
    # The best-so-far plot: values in degrees, the axis titled with the label and unit.
    assert figs["objective"]["label"] == "tip deflection (deg)"
    assert figs["best_so_far"]["objective"] == pytest.approx(degrees, rel=1e-12)
    best = [max(degrees[: i + 1]) for i in range(len(degrees))]
    assert figs["best_so_far"]["best"] == pytest.approx(best, rel=1e-12)
    # The campaign list's best: SI as the CLI's document, and in degrees as shown.
    shown = next(c for c in listing["campaigns"] if c["name"] == "tip")["progress"]["best"]
    assert shown["objective"] == pytest.approx(max(rad for _, rad in rows), rel=1e-12)
    assert shown["display"] == pytest.approx(max(degrees), rel=1e-12)
    assert shown["unit"] == "deg"
    # The campaign page: the table's column and the summary name the metric and unit.
    column = " ".join(page.by_id["objective-column"].split())
    assert column == "objective: tip deflection (deg)"
    assert "best tip deflection (deg) (maximize)" in [" ".join(d.split()) for d in page.dts]
    # The trial page: the objective in degrees, not the stored radians.
    text = " ".join(re.sub(r"<[^>]+>", " ", trial_page).split())
    assert f"objective (tip deflection (deg)) = {degrees[1]:.4g}" in text
