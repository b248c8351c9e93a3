"""``tentacle serve``: the live, read-only campaign dashboard in the browser (docs/dashboard.md).

Binds to 127.0.0.1 unless told otherwise; on any other address every request needs the
token (``--token``, or one generated and printed); it answers only the Host names it is
served as (``--allowed-host`` adds one). Optionally watches the database and sends
alerts (``--alert-webhook``/``--alert-email``) when a campaign completes, fails, reaches
stop_at or stalls.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import re
import socket
from typing import TYPE_CHECKING, Annotated

import typer

from orchestrator.errors import UserInputError
from orchestrator.plain_text import check_name

if TYPE_CHECKING:
    from orchestrator.alerts import DatabaseWatcher
    from orchestrator.web.readonly import ReadOnlyDatabase


def serve(
    db: Annotated[
        str,
        typer.Option("--db", help="Results database: an SQLAlchemy URL or a file path."),
    ] = "sqlite:///results.db",
    host: Annotated[
        str, typer.Option("--host", help="Address to bind (anything but loopback needs a token).")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", min=0, max=65535, help="TCP port.")] = 8050,
    token: Annotated[
        str | None,
        typer.Option(
            "--token",
            envvar="TENTACLE_TOKEN",
            help="Access token (default: none on loopback, generated otherwise).",
        ),
    ] = None,
    alert_webhook: Annotated[
        list[str] | None,
        typer.Option("--alert-webhook", help="POST Slack-style JSON here on an alert (repeat)."),
    ] = None,
    alert_email: Annotated[
        list[str] | None, typer.Option("--alert-email", help="E-mail alerts to this address.")
    ] = None,
    smtp: Annotated[
        str, typer.Option("--smtp", help="SMTP server for --alert-email, HOST[:PORT].")
    ] = "localhost:25",
    stalled_minutes: Annotated[
        float,
        typer.Option("--stalled-minutes", min=0.01, help="Alert when no trial came for this long."),
    ] = 30.0,
    allowed_host: Annotated[
        list[str] | None,
        typer.Option(
            "--allowed-host",
            help="Also answer as this host name, e.g. the lab PC's DNS name (repeat).",
        ),
    ] = None,
) -> None:
    """Serve the live campaign dashboard (read-only) over the results database."""
    import uvicorn

    from orchestrator.store.store import StoreError
    from orchestrator.web.app import create_app
    from orchestrator.web.readonly import ReadOnlyDatabase
    from orchestrator.web.security import allowed_hosts, is_loopback, new_token

    if token is not None and len(token) < 8:
        raise UserInputError("--token: use at least 8 characters")
    if token is None and not is_loopback(host):
        token = new_token()
    hosts = allowed_hosts(host, [_checked_host_name(h) for h in allowed_host or []])
    check_name(db, "--db")
    try:
        database = ReadOnlyDatabase(db)
    except StoreError as exc:
        raise UserInputError(f"--db {db}: {exc}") from None
    try:
        watcher = _alert_watcher(database, alert_webhook, alert_email, smtp, stalled_minutes)
        # Bound before the URL is printed: a busy port is one clear error, not a URL that
        # leads nowhere followed by uvicorn's traceback.
        sock = _bound_socket(host, port)
    except UserInputError:
        database.close()
        raise
    if hasattr(os, "nice"):
        os.nice(5)  # the campaign on the same PC comes first: the dashboard yields the CPU
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{sock.getsockname()[1]}/" + (f"?token={token}" if token else "")
    print(f"tentacle dashboard on {url}  (database {database.shown}; Ctrl-C stops)", flush=True)
    try:
        if watcher is not None:
            watcher.start()
        config = uvicorn.Config(create_app(database, token, hosts), log_level="warning")
        uvicorn.Server(config).run(sockets=[sock])
    finally:
        if watcher is not None:
            watcher.stop()
        sock.close()
        database.close()


# A DNS name (labels of letters, digits and '-'), optionally a '*.' wildcard for a domain.
_HOST_NAME = re.compile(r"(\*\.)?[a-z0-9]([a-z0-9-]*[a-z0-9])?(\.[a-z0-9]([a-z0-9-]*[a-z0-9])?)*")


def _checked_host_name(name: str) -> str:
    """An ``--allowed-host`` value: a host name or an IP address, without a port."""
    try:
        return str(ipaddress.ip_address(name))
    except ValueError:
        pass
    if not _HOST_NAME.fullmatch(name.lower()):
        raise UserInputError(
            f"--allowed-host {name!r}: not a host name (letters, digits, '-' and '.', "
            "optionally starting with '*.'; no port, no scheme)"
        )
    return name.lower()


def _bound_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to ``host:port`` for uvicorn, or a UserInputError saying why not."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            why = f"port {port} on {host} is in use (another server?); choose one with --port"
        elif exc.errno == errno.EACCES:
            why = f"port {port} on {host}: permission denied (ports below 1024 need root)"
        elif exc.errno == errno.EADDRNOTAVAIL:
            why = f"--host {host}: not an address of this machine"
        elif isinstance(exc, socket.gaierror):
            why = f"--host {host}: not an address or a name this machine resolves"
        else:
            why = f"cannot listen on {host} port {port}: {exc.strerror or exc}"
        raise UserInputError(why) from None
    sock.set_inheritable(True)
    return sock


def _alert_watcher(
    database: ReadOnlyDatabase,
    webhooks: list[str] | None,
    emails: list[str] | None,
    smtp: str,
    stalled_minutes: float,
) -> DatabaseWatcher | None:
    if not webhooks and not emails:
        return None
    from orchestrator.alerts import AlertsConfig, DatabaseWatcher, parse_smtp

    try:
        host, port = parse_smtp(smtp)
        config = AlertsConfig.model_validate(
            {
                "webhook": list(webhooks or []),
                "email": {"to": list(emails), "smtp_host": host, "smtp_port": port}
                if emails
                else None,
                "stalled_after_minutes": stalled_minutes,
            }
        )
    except ValueError as exc:
        raise UserInputError(f"alert options: {exc}") from None
    return DatabaseWatcher(database, config)


def register(app: typer.Typer) -> None:
    app.command("serve")(serve)
