"""``tentacle demo``: what ``make demo`` runs.

Runs ``campaigns/dry-run.yaml`` on the simulated rig into a fresh demo database, prints the
results table and writes the plots, so a newcomer sees the whole program work in a few
minutes without a tank: the real serial driver talking to the simulated firmware, the frozen
estimator, the optimiser, the store and the reports.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

REPO_ROOT = Path(__file__).resolve().parents[2]
DRY_RUN = REPO_ROOT / "campaigns" / "dry-run.yaml"


def demo(
    out: Annotated[
        Path, typer.Option("--out", help="folder for the demo database, log and plots")
    ] = Path("demo-output"),
    campaign: Annotated[
        Path, typer.Option("--campaign", help="the campaign file to run")
    ] = DRY_RUN,
) -> None:
    """Run the dry-run campaign on the simulated rig, print its results, write the plots."""
    from orchestrator.campaign.runner import run_campaign
    from orchestrator.config import load_campaign
    from orchestrator.console.terminal import stderr_console, styled
    from orchestrator.errors import UserInputError

    err = stderr_console()
    config = load_campaign(campaign)
    if not config.rig.simulated:
        raise UserInputError(f"{campaign}: the demo runs only on a simulated rig (sim://...)")
    out.mkdir(parents=True, exist_ok=True)
    db_path = out / "demo.db"
    # A demo starts fresh: remove only the files this command itself wrote last time.
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db_path}{suffix}").unlink(missing_ok=True)
    db_path.with_suffix(".log").unlink(missing_ok=True)
    db_url = f"sqlite:///{db_path}"
    err.print(
        styled("tentacle demo", "bold", f": running {campaign} on {config.rig.port} into {db_url}")
    )
    text = campaign.read_text(encoding="utf-8")
    outcome = run_campaign(config, text, db_url=db_url, where=str(campaign))
    err.print(f"campaign {outcome.campaign}: {outcome.stop_reason}")
    if outcome.exit_code:
        raise typer.Exit(outcome.exit_code)
    _show_results(config.name, db_url, out)


def _show_results(name: str, db_url: str, out: Path) -> None:
    """The results table and the plots, through the same code as ``tentacle results``."""
    from orchestrator.commands import results

    results.show(name, db=db_url, as_json=False)
    results.plot(name, out=out / "plots", db=db_url)


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)
