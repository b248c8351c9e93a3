"""The dashboard's Starlette application: pages, the JSON API, fixed static files.

Pages are server-rendered Jinja2 templates (autoescaped: every campaign name, reason and
the stored YAML is text, never markup); the live parts (tables, counters, plots) are filled
in by ``static/dashboard.js`` from the JSON API, which it polls through the small
``/api/.../state`` documents. No route takes a file path: the few static files are a fixed
name-to-file table, so no URL reaches the file system.

Store calls are blocking; Starlette runs each sync endpoint in its thread pool, and every
read is one short read-only transaction (``orchestrator.web.readonly``).
"""

from __future__ import annotations

import datetime as dt
import json
import threading
from pathlib import Path
from typing import Any

import jinja2
from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, Response
from starlette.routing import Route

from orchestrator.store.blobs import jsonable
from orchestrator.store.store import CampaignRecord
from orchestrator.web import documents, figures
from orchestrator.web.readonly import ReadOnlyDatabase
from orchestrator.web.security import LOOPBACK_NAMES, AccessMiddleware
from orchestrator.web.twin_series import TwinSeries

HERE = Path(__file__).resolve().parent
# The trial index and attempt columns are INTEGER: 32 bits on PostgreSQL.
MAX_STORED_INT = 2**31 - 1


def _plotly_js() -> Path:
    import plotly

    return Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"


# The only files the server ever reads from disk, by fixed name.
STATIC: dict[str, tuple[Any, str]] = {
    "dashboard.js": (lambda: HERE / "static" / "dashboard.js", "text/javascript"),
    "dashboard.css": (lambda: HERE / "static" / "dashboard.css", "text/css"),
    "plotly.min.js": (_plotly_js, "text/javascript"),
}

_templates = jinja2.Environment(
    loader=jinja2.FileSystemLoader(HERE / "templates"),
    autoescape=True,
    undefined=jinja2.StrictUndefined,
)


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


def _dumps(doc: Any) -> bytes:
    try:  # the documents are plain JSON already, as a rule: skip the slow walk
        text = json.dumps(doc, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError):  # numpy values, NaN: make them plain (NaN -> null)
        text = json.dumps(jsonable(doc), allow_nan=False, separators=(",", ":"))
    return text.encode()


def _json(doc: Any) -> Response:
    return _json_body(_dumps(doc))


def _json_body(body: bytes) -> Response:
    return Response(body, media_type="application/json", headers={"Cache-Control": "no-store"})


def _page(name: str, status_code: int = 200, **context: Any) -> HTMLResponse:
    html = _templates.get_template(name).render(**context)
    return HTMLResponse(html, status_code=status_code, headers={"Cache-Control": "no-store"})


class Dashboard:
    """The endpoints, over one read-only database."""

    def __init__(self, db: ReadOnlyDatabase) -> None:
        self.db = db
        self.posteriors = figures.PosteriorCache()
        self.twins = TwinSeries()  # the twin's prediction of each trial (twin_series.py)
        # (document, campaign id) -> (fingerprint, JSON bytes): a page polling a campaign
        # that has not changed is answered without reading or encoding its trials again.
        self._bodies: dict[tuple[str, int], tuple[Any, bytes]] = {}
        threading.Thread(target=self._warm, name="tentacle-warm", daemon=True).start()

    def _warm(self) -> None:
        """Parse every stored campaign file and read its trials once, before the first visit."""
        try:
            for record in self.db.store.list_campaigns():
                self._cached("trials", record, lambda r=record: self._trials_document(r))
                self._cached("figures", record, lambda r=record: self._figures(r))
        except Exception:  # only a head start: a failure shows on the first real request
            pass

    def _cached(self, kind: str, record: CampaignRecord, build: Any) -> Response:
        key = (self.db.fingerprint(record.id), record.updated_at, record.status)
        hit = self._bodies.get((kind, record.id))
        if hit is None or hit[0] != key:
            hit = (key, _dumps(build()))
            self._bodies[(kind, record.id)] = hit
        return _json_body(hit[1])

    # -- lookups -------------------------------------------------------------------
    def _campaign(self, request: Request) -> CampaignRecord:
        name = request.path_params["name"]
        # A NUL is in no stored name, and PostgreSQL refuses it in a query (a 500).
        record = None if "\x00" in name else self.db.store.get_campaign(name)
        if record is None:
            raise HTTPException(404, f"no campaign named {name!r}")
        return record

    def _trial(self, request: Request, record: CampaignRecord) -> Any:
        index = request.path_params["index"]
        attempt_text = request.query_params.get("attempt")
        try:
            attempt = None if attempt_text is None else int(attempt_text)
        except ValueError:
            raise HTTPException(
                400, f"attempt: expected a whole number, got {attempt_text!r}"
            ) from None
        # Beyond the columns' range no trial can exist, and the database driver would
        # refuse the number (an OverflowError, a 500) rather than find nothing.
        in_range = all(abs(n) <= MAX_STORED_INT for n in (index, attempt or 0))
        trial = self.db.store.trial_by_index(record.id, index, attempt) if in_range else None
        if trial is None:
            which = f" attempt {attempt}" if attempt is not None else ""
            raise HTTPException(404, f"campaign {record.name!r} has no trial {index}{which}")
        return trial

    # -- API -----------------------------------------------------------------------
    def api_campaigns(self, request: Request) -> Response:
        return _json(documents.campaigns_document(self.db, _now()))

    def api_trials(self, request: Request) -> Response:
        record = self._campaign(request)
        return self._cached("trials", record, lambda: self._trials_document(record))

    def _trials_document(self, record: CampaignRecord) -> dict[str, Any]:
        return documents.trials_document(record, self.db.trials(record.id))

    def api_trial(self, request: Request) -> Response:
        record = self._campaign(request)
        trial = self._trial(request, record)
        return _json(documents.trial_document(self.db.store, record.name, trial))

    def api_state(self, request: Request) -> Response:
        return _json(self.db.fingerprint())

    def api_campaign_state(self, request: Request) -> Response:
        record = self._campaign(request)
        return _json({"status": record.status, **self.db.fingerprint(record.id)})

    def api_figures(self, request: Request) -> Response:
        """Best-so-far and Fig. 5 for the campaign page (cheap: no GP)."""
        record = self._campaign(request)
        return self._cached("figures", record, lambda: self._figures(record))

    def _figures(self, record: CampaignRecord) -> dict[str, Any]:
        trials = self.db.trials(record.id)
        config = documents.stored_config(record)
        objective = documents.objective_display(config)
        return {
            "objective": objective,
            "best_so_far": documents.best_so_far(trials, objective),
            "twin": self.twins.get(record.id, trials, config, objective["scale"]),
            "fig5": None if config is None else figures.fig5_document(trials, config.f0_hz),
            "progress": documents.progress_json(record, trials, config, _now()),
            "status": record.status,
            "status_reason": record.status_reason,
        }

    def api_posterior(self, request: Request) -> Response:
        record = self._campaign(request)
        config = documents.stored_config(record)
        if config is None:
            raise HTTPException(404, f"campaign {record.name!r}: its stored file does not parse")
        trials = self.db.trials(record.id)
        return _json(self.posteriors.get(record.id, trials, config))

    def api_pareto(self, request: Request) -> Response:
        """The Pareto view (several objectives; one: the objective alone)."""
        record = self._campaign(request)
        config = documents.stored_config(record)
        if config is None:
            raise HTTPException(404, f"campaign {record.name!r}: its stored file does not parse")
        return self._cached(
            "pareto", record, lambda: figures.pareto_document(config, self.db.trials(record.id))
        )

    def api_traces(self, request: Request) -> Response:
        record = self._campaign(request)
        trial = self._trial(request, record)
        config = documents.stored_config(record)
        length = config.length_m if config is not None else 0.22
        return _json(figures.traces_document(self.db.store, trial, length))

    # -- pages ---------------------------------------------------------------------
    def index(self, request: Request) -> Response:
        return _page("index.html", database=self.db.shown)

    def campaign_page(self, request: Request) -> Response:
        record = self._campaign(request)
        config = documents.stored_config(record)
        objectives = len(config.objectives or ()) if config is not None else 0
        return _page(
            "campaign.html",
            campaign=record,
            objective=documents.objective_display(config),
            several_objectives=objectives > 1,
            boot=json.dumps({"campaign": record.name, "objectives": objectives}),
        )

    def trial_page(self, request: Request) -> Response:
        record = self._campaign(request)
        trial = self._trial(request, record)
        doc = documents.trial_document(self.db.store, record.name, trial)["trial"]
        boot = {"campaign": record.name, "index": trial.index, "attempt": trial.attempt}
        objective = documents.objective_display(documents.stored_config(record))
        return _page(
            "trial.html",
            campaign=record,
            trial=doc,
            objective=objective,
            boot=json.dumps(boot),
            pretty=_pretty,
        )

    def static(self, request: Request) -> Response:
        entry = STATIC.get(request.path_params["name"])
        if entry is None:
            raise HTTPException(404, "no such file")
        path, media = entry
        return FileResponse(path(), media_type=media, headers={"Cache-Control": "max-age=3600"})

    def routes(self) -> list[Route]:
        # A stored name may hold "/" (only campaign files forbid it), so names match as
        # paths; the more specific routes come first.
        api = "/api/campaigns/{name:path}"
        return [
            Route("/", self.index),
            Route("/campaigns/{name:path}/trials/{index:int}", self.trial_page),
            Route("/campaigns/{name:path}", self.campaign_page),
            Route("/api/state", self.api_state),
            Route("/api/campaigns", self.api_campaigns),
            Route(f"{api}/trials/{{index:int}}/traces", self.api_traces),
            Route(f"{api}/trials/{{index:int}}", self.api_trial),
            Route(f"{api}/trials", self.api_trials),
            Route(f"{api}/state", self.api_campaign_state),
            Route(f"{api}/figures", self.api_figures),
            Route(f"{api}/posterior", self.api_posterior),
            Route(f"{api}/pareto", self.api_pareto),
            Route("/static/{name}", self.static),
        ]


def _pretty(value: Any) -> str:
    return json.dumps(jsonable(value), indent=2, sort_keys=True)


async def _http_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, HTTPException)
    if request.url.path.startswith("/api/"):
        return JSONResponse({"error": exc.detail}, status_code=exc.status_code)
    return _page("error.html", status_code=exc.status_code, message=exc.detail)


async def _database_down(request: Request, exc: Exception) -> Response:
    """The database stopped answering mid-request (PostgreSQL down, the file replaced or
    damaged): 503, saying so, never a 500; the next poll tries again."""
    message = f"the results database is not answering ({type(exc).__name__}); retrying"
    if request.url.path.startswith("/api/"):
        return JSONResponse({"error": message}, status_code=503, headers={"Retry-After": "5"})
    return _page("error.html", status_code=503, message=message)


def create_app(
    db: ReadOnlyDatabase, token: str | None = None, hosts: list[str] | None = None
) -> Any:
    """The ASGI app: the dashboard's routes behind the access rules.

    ``hosts`` are the Host names it answers to (``security.allowed_hosts``; default the
    loopback names); any other Host header is 400 (DNS rebinding, see ``security``)."""
    dashboard = Dashboard(db)
    from sqlalchemy.exc import DBAPIError

    from orchestrator.store.errors import DatabaseUnavailable, StoreError

    handlers = {
        HTTPException: _http_error,
        # The Store's names for a database that failed a read or went away mid-request.
        StoreError: _database_down,
        DatabaseUnavailable: _database_down,
        DBAPIError: _database_down,  # a query outside the Store's guard
    }
    app = Starlette(routes=dashboard.routes(), exception_handlers=handlers)
    trusted = TrustedHostMiddleware(
        app, allowed_hosts=hosts or list(LOOPBACK_NAMES), www_redirect=False
    )
    return AccessMiddleware(trusted, token)
