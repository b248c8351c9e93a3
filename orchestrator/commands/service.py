"""``tentacle service install FILE``: keep a campaign alive across reboots.

Writes a systemd user unit (Linux) whose command starts the campaign, or resumes it if the
database has it already (``tentacle run FILE --resume-if-started``), restarted after a crash
or a lost rig but not after bad input or a finished budget; prints the launchd (macOS) and
Task Scheduler (Windows) equivalents. ``--print`` writes nothing. No torch here.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from orchestrator.console.terminal import say
from orchestrator.errors import UserInputError

app = typer.Typer(help="Keep a campaign running across reboots (a systemd user unit).")

# Exit statuses a restart cannot mend: bad input, and paused for approval (docs/campaigns.md).
NO_RESTART_EXIT = (2, 3)
RESTART_DELAY_S = 30
# A campaign that fails five times in an hour is left stopped: something needs a person.
START_LIMIT_BURST = 5


def unit_name(campaign: str) -> str:
    return f"tentacle-{campaign}.service"


def user_unit_dir() -> Path:
    """Where systemd looks for user units: $XDG_CONFIG_HOME/systemd/user."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "systemd" / "user"


def tentacle_command() -> list[str]:
    """This installation's own program: the ``tentacle`` script beside this Python, or
    ``python -m orchestrator`` where there is none (an editable checkout)."""
    script = Path(sys.executable).parent / "tentacle"
    return [str(script)] if script.exists() else [sys.executable, "-m", "orchestrator"]


def systemd_quote(word: str) -> str:
    """One ExecStart word as systemd reads it: quoted, with ``%`` and ``$`` kept literal."""
    escaped = word.replace("\\", "\\\\").replace('"', '\\"')
    return '"' + escaped.replace("%", "%%").replace("$", "$$") + '"'


def service_command(file: Path, db: str | None) -> list[str]:
    command = [*tentacle_command(), "run", str(file), "--resume-if-started"]
    return command + (["--db", db] if db else [])


def systemd_unit(campaign: str, file: Path, command: list[str]) -> str:
    no_restart = " ".join(str(code) for code in NO_RESTART_EXIT)
    return "\n".join(
        [
            "[Unit]",
            f"Description=tentacle campaign {campaign} ({file.name})",
            "After=network-online.target",
            "Wants=network-online.target",
            "StartLimitIntervalSec=3600",
            f"StartLimitBurst={START_LIMIT_BURST}",
            "",
            "[Service]",
            "Type=simple",
            f"WorkingDirectory={systemd_quote(str(file.parent))}",
            "ExecStart=" + " ".join(systemd_quote(word) for word in command),
            "Environment=PYTHONUNBUFFERED=1",
            "Restart=on-failure",
            f"RestartSec={RESTART_DELAY_S}",
            f"RestartPreventExitStatus={no_restart}",
            "SuccessExitStatus=143",  # a stop (SIGTERM) is a clean pause, resumable
            "KillSignal=SIGTERM",
            "TimeoutStopSec=30",
            "",
            "[Install]",
            "WantedBy=default.target",
            "",
        ]
    )


def launchd_plist(campaign: str, file: Path, command: list[str]) -> str:
    from xml.sax.saxutils import escape

    args = "".join(f"\n    <string>{escape(word)}</string>" for word in command)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<plist version="1.0"><dict>\n'
        f"  <key>Label</key><string>org.tentacle.{escape(campaign)}</string>\n"
        f"  <key>ProgramArguments</key><array>{args}\n  </array>\n"
        f"  <key>WorkingDirectory</key><string>{escape(str(file.parent))}</string>\n"
        "  <key>RunAtLoad</key><true/>\n"
        "  <key>KeepAlive</key><dict><key>SuccessfulExit</key><false/></dict>\n"
        "</dict></plist>\n"
    )


def schtasks_line(campaign: str, command: list[str]) -> str:
    program = " ".join(f'\\"{word}\\"' if " " in word else word for word in command)
    return f'schtasks /Create /SC ONSTART /TN tentacle-{campaign} /TR "{program}" /RL LIMITED'


@app.command()
def install(
    file: Annotated[Path, typer.Argument(help="campaign YAML file", show_default=False)],
    db: Annotated[
        str | None,
        typer.Option("--db", help="results database (default: the file's)", metavar="URL"),
    ] = None,
    print_only: Annotated[
        bool, typer.Option("--print", help="print the unit, write nothing")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON document on stdout")] = False,
) -> None:
    """Write a systemd user unit that runs (or resumes) the campaign, after a reboot too.

    Examples:

      tentacle service install my-campaign.yaml
      tentacle service install my-campaign.yaml --db sqlite:///tank.db --print

    Then: systemctl --user daemon-reload; systemctl --user enable --now tentacle-NAME.service;
    loginctl enable-linger (so it starts at boot before anyone logs in).
    """
    from orchestrator.config.loading import load_campaign

    file = file.resolve()
    config = load_campaign(file)  # a bad file is refused here, not at 3 a.m.
    command = service_command(file, db)
    unit = systemd_unit(config.name, file, command)
    path = user_unit_dir() / unit_name(config.name)
    if not print_only:
        _write_new(path, unit)
    if as_json:
        document = {
            "unit": str(path),
            "written": not print_only,
            "exec_start": command,
            "systemd": unit,
            "launchd": launchd_plist(config.name, file, command),
            "schtasks": schtasks_line(config.name, command),
        }
        typer.echo(json.dumps(document))
        return
    _explain(config.name, file, command, unit, path, print_only)


def _write_new(path: Path, unit: str) -> None:
    """Write the unit whole (a temporary file renamed over it): never half a unit."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".service.partial")
        partial.write_text(unit, encoding="utf-8")
        partial.replace(path)
    except OSError as exc:
        raise UserInputError(f"cannot write the unit {path}: {exc}") from None


def _explain(
    campaign: str, file: Path, command: list[str], unit: str, path: Path, print_only: bool
) -> None:
    # Plain text on stdout (typer.echo): commands to copy, never wrapped or read as markup.
    if print_only:
        typer.echo(unit)
    else:
        say(f"wrote {path}")
    name = unit_name(campaign)
    for line in (
        "",
        "Linux (systemd), to start it now and after every reboot:",
        "  systemctl --user daemon-reload",
        f"  systemctl --user enable --now {name}",
        "  loginctl enable-linger   # user units start at boot without a login",
        f"  journalctl --user -u {name} -f   # its output",
        "",
        "macOS (launchd): save as ~/Library/LaunchAgents/"
        f"org.tentacle.{campaign}.plist, then launchctl load it:",
        launchd_plist(campaign, file, command),
        "Windows (Task Scheduler), in an administrator prompt:",
        "  " + schtasks_line(campaign, command),
    ):
        typer.echo(line)
