"""`tentacle serve` against a real uvicorn server on a free local port.

Independent truths: the CLI's own `--json` documents (the API must match them), the
database read with Python's `sqlite3`, the bytes of the database file, Python's HTML parser
for what a browser would treat as markup, and plain `http.client` requests.
"""

from __future__ import annotations

import hashlib
import html.parser
import json
import math
import sqlite3
import urllib.parse
from pathlib import Path

import numpy as np
import pytest

from orchestrator.store import Store
from tests.testing.cli import run_tentacle
from tests.testing.dashboard import serving, token_in, write_campaign

HOSTILE = "<script>alert(1)</script>"
HOSTILE_YAML = "name: x\n# </pre><img src=x onerror=alert(2)>\n"


@pytest.fixture(scope="module")
def campaign_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("dash")
    done = run_tentacle("run", str(write_campaign(folder, trials=3)), cwd=folder)
    assert done.returncode == 0, done.stderr[-3000:]
    db = folder / "r.db"
    with Store.open(f"sqlite:///{db}") as store:  # a campaign no campaign file could name
        store.create_campaign(HOSTILE, HOSTILE_YAML, "0" * 64, "test")
    return db


def cli_json(db: Path, *args: str) -> dict:
    done = run_tentacle("results", *args, "--db", str(db), "--json", cwd=db.parent)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


class Markup(html.parser.HTMLParser):
    """What a browser would see as elements: scripts (src, inline text), h1 text, handlers."""

    def __init__(self) -> None:
        super().__init__()
        self.scripts: list[dict[str, str]] = []
        self.handlers: list[str] = []
        self.h1 = ""
        self._in: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.handlers += [k for k, _ in attrs if k.startswith("on")]
        if tag == "script":
            self.scripts.append({"src": dict(attrs).get("src") or "", "text": ""})
        self._in = tag

    def handle_endtag(self, tag: str) -> None:
        self._in = None

    def handle_data(self, data: str) -> None:
        if self._in == "script":
            self.scripts[-1]["text"] += data
        elif self._in == "h1":
            self.h1 += data


def parsed(body: bytes) -> Markup:
    m = Markup()
    m.feed(body.decode())
    return m


def assert_served_as_the_cli(db: Path, listing: dict, trials: dict) -> None:
    """The served campaign list and campaign web's trials are what ``tentacle results
    list/show --json`` prints (the list less its progress column)."""
    cli = cli_json(db, "list")
    assert [{k: v for k, v in c.items() if k != "progress"} for c in listing["campaigns"]] == (
        cli["campaigns"]
    )
    assert trials == cli_json(db, "show", "web")


def test_api_mirrors_the_cli_json_documents(campaign_db: Path) -> None:
    with serving(campaign_db) as srv:
        listing = srv.json("/api/campaigns")
        trials = srv.json("/api/campaigns/web/trials")
        one = srv.json("/api/campaigns/web/trials/1")
    assert_served_as_the_cli(campaign_db, listing, trials)
    assert one == cli_json(campaign_db, "trial", "web", "1")
    # Progress: 3 of 3 finished, best = the largest TWI in the database.
    con = sqlite3.connect(f"file:{campaign_db}?mode=ro", uri=True)
    top = con.execute("SELECT max(objective) FROM trials WHERE status='completed'").fetchone()[0]
    con.close()
    web = next(c for c in listing["campaigns"] if c["name"] == "web")
    assert web["progress"]["finished_slots"] == 3 and web["progress"]["max_trials"] == 3
    assert web["progress"]["best"]["objective"] == top


def test_the_posterior_marks_the_cli_best_by_the_model_in_display_units(
    campaign_db: Path,
) -> None:
    with serving(campaign_db) as srv:
        post = srv.json("/api/campaigns/web/posterior")
    cli = cli_json(campaign_db, "best", "web", "--model")["best_by_model"]
    best = post["best"]
    deg = 180 / math.pi  # the plot documents speak degrees; the CLI's JSON radians
    assert best["model"]["frequency_hz"] == pytest.approx(cli["model"]["frequency_hz"])
    assert best["model"]["amplitude_deg"] == pytest.approx(cli["model"]["amplitude_rad"] * deg)
    for key, si in (("mean", "posterior_mean"), ("ci_low", "ci_low"), ("ci_high", "ci_high")):
        assert best["model"][key] == pytest.approx(cli["model"][si])  # TWI: no unit
    con = sqlite3.connect(f"file:{campaign_db}?mode=ro", uri=True)
    top = con.execute(
        "SELECT \"index\", objective, amplitude_deg FROM trials WHERE status='completed' "
        "ORDER BY objective DESC LIMIT 1"
    ).fetchone()
    con.close()
    assert (best["observed"]["index"], best["observed"]["objective"]) == (top[0], top[1])
    assert best["observed"]["amplitude_deg"] == pytest.approx(top[2])


def test_figures_and_traces_match_the_database(campaign_db: Path) -> None:
    con = sqlite3.connect(f"file:{campaign_db}?mode=ro", uri=True)
    objectives = [
        r[0] for r in con.execute('SELECT objective FROM trials ORDER BY "index", attempt')
    ]
    tid, f_hz = con.execute('SELECT id, frequency_hz FROM trials WHERE "index" = 1').fetchone()
    t_blob = con.execute(
        "SELECT data FROM blobs WHERE trial_id = ? AND name = 'recording.t_s'", (tid,)
    ).fetchone()[0]
    con.close()
    import io

    t_s = np.load(io.BytesIO(t_blob), allow_pickle=False)
    with serving(campaign_db) as srv:
        figs = srv.json("/api/campaigns/web/figures")
        traces = srv.json("/api/campaigns/web/trials/1/traces")
        page_status, _, page = srv.get("/campaigns/web/trials/1")
    assert figs["best_so_far"]["objective"] == objectives
    assert figs["best_so_far"]["best"] == list(np.maximum.accumulate(objectives))
    rec = traces["recording"]
    assert rec["t_s"][0] == t_s[0] and len(rec["t_s"]) <= 2000
    assert len(rec["pressure_kpa"]) == 3 and len(rec["pressure_kpa"][0]) == len(rec["t_s"])
    assert len(traces["shape"]["coords"]) == 2  # q1, q2 of the affine shape
    cycle = traces["cycle"]
    # 12 snapshots spread over the last cycle: they span less than one period.
    assert len(cycle["estimated_mm"]) == 12
    assert cycle["t_s"][-1] - cycle["t_s"][0] < 1.0 / f_hz
    # The tentacle's centerline is 220 mm long (the twin's default length).
    seg = np.diff(np.array(cycle["estimated_mm"][0]), axis=0)
    assert math.isclose(np.hypot(seg[:, 0], seg[:, 1]).sum(), 220.0, rel_tol=0.02)
    assert page_status == 200 and b"twin's truth" in page


def test_a_hostile_campaign_name_and_file_show_as_text(campaign_db: Path) -> None:
    quoted = urllib.parse.quote(HOSTILE, safe="")
    with serving(campaign_db) as srv:
        status, headers, body = srv.get(f"/campaigns/{quoted}")
        _, _, index = srv.get("/")
        listing = srv.json("/api/campaigns")
        missing_status, _, missing = srv.get(f"/campaigns/{quoted}x")
    assert status == 200
    page = parsed(body)
    assert page.h1 == HOSTILE  # shown as text: the parser saw characters, not a tag
    assert page.handlers == []  # the <img onerror=...> in the YAML did not become an element
    assert HOSTILE.encode() not in body and b"&lt;script&gt;alert(1)&lt;/script&gt;" in body
    for p in (page, parsed(index), parsed(missing)):
        assert all(s["src"].startswith("/static/") and not s["text"].strip() for s in p.scripts)
    assert missing_status == 404 and HOSTILE.encode() not in missing
    assert "script-src 'self'" in headers["content-security-policy"]
    assert HOSTILE in [c["name"] for c in listing["campaigns"]]


def test_off_loopback_every_request_needs_the_generated_token(campaign_db: Path) -> None:
    paths = ["/", "/campaigns/web", "/api/campaigns", "/api/campaigns/web/trials/0"]
    paths += ["/static/dashboard.js", "/api/state", "/nowhere"]
    with serving(campaign_db, "--host", "0.0.0.0") as srv:
        token = token_in(srv.banner)
        assert len(token) >= 24
        for path in paths:
            assert srv.get(path)[0] == 401, path
            assert srv.get(path, {"Authorization": "Bearer wrong-token"})[0] == 401, path
            assert srv.get(f"{path}?token={token}x")[0] == 401, path
        status, headers, _ = srv.get(f"/?token={token}")
        assert status == 200
        cookie = headers["set-cookie"].split(";")[0]
        assert "HttpOnly" in headers["set-cookie"] and "SameSite=Strict" in headers["set-cookie"]
        assert srv.get("/campaigns/web", {"Cookie": cookie})[0] == 200
        assert srv.get("/api/campaigns", {"Authorization": f"Bearer {token}"})[0] == 200


def test_a_given_token_is_checked_on_loopback_too(campaign_db: Path) -> None:
    with serving(campaign_db, "--token", "s3cret-token-value") as srv:
        assert "?token=s3cret-token-value" in srv.banner
        assert srv.get("/api/campaigns")[0] == 401
        assert srv.get("/api/campaigns?token=s3cret-token-value")[0] == 200


def test_nothing_writes_and_no_url_reaches_the_file_system(campaign_db: Path) -> None:
    before = hashlib.sha256(campaign_db.read_bytes()).hexdigest()
    with serving(campaign_db) as srv:
        for method in ("POST", "PUT", "DELETE", "PATCH"):
            assert srv.get("/api/campaigns/web/trials", method=method)[0] == 405
        for path in (
            "/static/../app.py",
            "/static/%2e%2e%2fapp.py",
            "/static/..%2F..%2Fpyproject.toml",
            "/static/templates/base.html",
            "/campaigns/..%2F..%2Fetc%2Fpasswd",
            "/../../etc/passwd",
        ):
            status, _, body = srv.get(path)
            assert status == 404, path
            assert b"root:" not in body and b"import" not in body
        for _ in range(20):
            srv.json("/api/campaigns")
            srv.json("/api/campaigns/web/trials")
    assert hashlib.sha256(campaign_db.read_bytes()).hexdigest() == before
    con = sqlite3.connect(campaign_db)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_serve_refuses_a_missing_database(tmp_path: Path) -> None:
    done = run_tentacle("serve", "--db", str(tmp_path / "none.db"), cwd=tmp_path, timeout=120)
    assert done.returncode == 2
    message = done.stderr.replace("\n", "")  # rich may fold a long temp path
    assert "no database at" in message and "none.db" in message
    assert not (tmp_path / "none.db").exists()


def test_the_servers_trial_read_equals_the_stores_and_follows_new_commits(
    campaign_db: Path, tmp_path: Path
) -> None:
    import shutil

    from orchestrator.web.readonly import ReadOnlyDatabase

    db = tmp_path / "copy.db"
    shutil.copy(campaign_db, db)  # the campaign's writer is closed: the file is complete
    reader = ReadOnlyDatabase(str(db))
    try:
        with Store.open(f"sqlite:///{db}") as store:
            c = store.get_campaign("web")
            assert c is not None
            assert reader.trials(c.id) == store.trials(c.id)
            tid = store.begin_trial(c.id, 3, 2.0, 20.0, 0.625, {"phase": "model"})
            seen = reader.trials(c.id)  # a new attempt: the cached list is read again
            assert seen == store.trials(c.id) and seen[-1].status == "running"
            store.mark_trial(tid, "interrupted", "test")
            seen = reader.trials(c.id)
            assert seen == store.trials(c.id) and seen[-1].status == "interrupted"
    finally:
        reader.close()


@pytest.mark.parametrize("revision", ["0001_initial", "0002_campaign_lease"])
def test_an_older_schema_is_served_as_the_cli_reads_it_and_left_as_it_is(
    campaign_db: Path, tmp_path: Path, revision: str
) -> None:
    """A database from before the lease (0001) or the workers (0002) tables: the dashboard
    reads it without upgrading it (the file's bytes unchanged) and its API equals what the
    read-only CLI commands print for the same file."""
    import shutil

    from alembic import command

    from orchestrator.store.schema import _alembic_config

    db = tmp_path / "old.db"
    shutil.copy(campaign_db, db)
    with Store.open(f"sqlite:///{db}") as store, store._engines[0].begin() as conn:
        command.downgrade(_alembic_config(conn), revision)  # type: ignore[arg-type]
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    with serving(db) as srv:
        listing = srv.json("/api/campaigns")
        trials = srv.json("/api/campaigns/web/trials")
    assert_served_as_the_cli(db, listing, trials)
    assert len(trials["trials"]) == 3
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    assert con.execute("SELECT version_num FROM alembic_version").fetchall() == [(revision,)]
    con.close()
