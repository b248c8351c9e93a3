"""The runner's bookkeeping, the trial plan and the resume rules, without a rig.

Truths here are hand-derived: a trial's tank time from the wave's closed form
(cycles / f plus the waits), and the slot/attempt scenarios worked out on paper below.
The store is the real SQLite store in a temporary folder.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from rich.console import Console

from drivers.waveform import Waveform
from orchestrator.campaign.plan import Park, Rest, RunWaveform, Settle, Tare, execute, plan_trial
from orchestrator.campaign.runner import log_path_for, open_campaign, slot_state
from orchestrator.config import CampaignConfig, parse_campaign
from orchestrator.console.display import CampaignDisplay, Progress
from orchestrator.errors import RunFailed, UserInputError
from orchestrator.store import Store
from tests.testing.campaign import DEFAULT, campaign_yaml

UNIT = {
    "name": "unit",
    "rig": {"port": "sim://dragonskin?seed=1"},
    "search_space": {"frequency": {"min": 0.1, "max": 1.5, "unit": "ratio"}},
    "failure_budget": {"max_consecutive": 3, "max_total": 5, "retries": 1},
}
CAMPAIGN = campaign_yaml(bare=True, budget={"max_trials": 10}, **UNIT)


def _config(text: str = CAMPAIGN) -> CampaignConfig:
    return parse_campaign(text, "unit.yaml")


# ---------------------------------------------------------------------------- the plan


def test_plan_steps_and_tank_time_follow_the_protocol() -> None:
    plan = plan_trial(
        7, 2.0, math.radians(20), warmup_cycles=2, measured_cycles=10, settle_s=3, rest_s=5
    )
    assert plan.acquire == (
        Tare(7),
        Settle(3),
        RunWaveform(Waveform(2.0, math.radians(20), 0.0, 2, 10), 7),
        Park(),
    )
    assert plan.recover == (Rest(5),)
    # 12 cycles at 2 Hz = 6 s of wave, plus 3 s settling and 5 s rest.
    assert plan.physical_seconds == pytest.approx(14.0)
    text = "\n".join(plan.describe())
    assert "2 Hz" in text and "20 deg" in text and "2+10 cycles" in text


class _ScriptRig:
    """Records what a plan asks of it; ``aborted`` flips when the tare runs (a second
    Ctrl-C during the tare whose own exception was lost)."""

    def __init__(self, abort_during_tare: bool) -> None:
        self.calls: list[str] = []
        self.abort_during_tare = abort_during_tare
        self.aborted = False
        self.run_abort_check: object = None

    def tare(self, trial_index: int = 0) -> None:
        self.calls.append("tare")
        self.aborted = self.abort_during_tare

    def run(
        self,
        waveform: Waveform,
        *,
        trial_index: int,
        abort_check: Callable[[], None] | None = None,
    ) -> str:
        self.calls.append("run")
        self.run_abort_check = abort_check
        return "recording"

    def park(self) -> None:
        self.calls.append("park")


class _Abort(BaseException):
    pass


@pytest.mark.parametrize("abort_during_tare", [False, True])
def test_execute_checks_for_an_abort_before_each_step_and_hands_the_check_to_the_wave(
    abort_during_tare: bool,
) -> None:
    plan = plan_trial(3, 1.0, 0.1, warmup_cycles=0, measured_cycles=1, settle_s=1, rest_s=0)
    rig = _ScriptRig(abort_during_tare)

    def check() -> None:
        if rig.aborted:
            raise _Abort

    waits: list[float] = []
    if abort_during_tare:
        with pytest.raises(_Abort):
            execute(plan.acquire, rig, wait=waits.append, abort_check=check)
        assert rig.calls == ["tare"] and waits == []  # nothing after the tare started
    else:
        assert execute(plan.acquire, rig, wait=waits.append, abort_check=check) == "recording"
        assert rig.calls == ["tare", "run", "park"] and waits == [1.0]
        assert rig.run_abort_check is check  # the wave polls the same check mid-wave


def test_plan_without_waits_or_tare_is_just_run_and_park() -> None:
    plan = plan_trial(0, 1.0, 0.1, warmup_cycles=0, measured_cycles=1, tare=False)
    assert [type(s).__name__ for s in plan.steps] == ["RunWaveform", "Park"]
    assert plan.physical_seconds == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs,word",
    [({"settle_s": -1.0}, "settle_s"), ({"rest_s": math.nan}, "rest_s"), ({"index": -1}, "index")],
)
def test_plan_rejects_bad_values(kwargs: dict, word: str) -> None:
    index = kwargs.pop("index", 0)
    with pytest.raises(ValueError, match=word):
        plan_trial(index, 1.0, 0.1, warmup_cycles=1, measured_cycles=1, **kwargs)


# ---------------------------------------------------------------------------- slot state


def _trial(store: Store, cid: int, index: int, status: str, value: float | None = None) -> None:
    tid = store.begin_trial(cid, index, 1.0 + index, 20.0, None, {"phase": "initial"})
    if status == "interrupted":
        store.mark_trial(tid, "interrupted", "test")
    else:
        scores = None if value is None else {"twi": value}
        store.finish_trial(tid, status, reason=status, scores=scores, objective=value)


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    s = Store.open(f"sqlite:///{tmp_path / 'r.db'}")
    yield s
    s.close()


def test_slot_state_scenario(store: Store) -> None:
    config = _config()
    cid = store.create_campaign("unit", CAMPAIGN, "h", "0").id
    # index 0: completed (0.4).  index 1: failed twice -> past retries=1, given up.
    # index 2: abandoned.  index 3: failed once, then completed (0.7).
    # index 4: failed once -> to be retried.
    _trial(store, cid, 0, "completed", 0.4)
    _trial(store, cid, 1, "failed")
    _trial(store, cid, 1, "failed")
    _trial(store, cid, 2, "abandoned")
    _trial(store, cid, 3, "failed")
    _trial(store, cid, 3, "completed", 0.7)
    _trial(store, cid, 4, "failed")
    state = slot_state(config, store.trials(cid))
    assert state.finished_slots == 4  # 0, 1 (given up), 2, 3
    assert state.next_index == 5
    assert state.retry is not None and state.retry.index == 4
    assert [(o.frequency_hz, o.status) for o in state.observations] == [
        (1.0, "completed"),
        (2.0, "abandoned"),  # the given-up setting is avoided like an abandoned one
        (3.0, "abandoned"),
        (4.0, "completed"),
    ]
    assert [o.value for o in state.observations if o.status == "completed"] == [0.4, 0.7]
    assert state.total_failures == 4
    assert state.consecutive_failures == 1  # only index 4's failure since the last completion
    assert state.best is not None and state.best.index == 3


def test_interrupted_slot_is_rerun_before_a_new_one(store: Store) -> None:
    config = _config()
    cid = store.create_campaign("unit", CAMPAIGN, "h", "0").id
    _trial(store, cid, 0, "completed", 0.5)
    _trial(store, cid, 1, "interrupted")
    state = slot_state(config, store.trials(cid))
    assert state.retry is not None and state.retry.index == 1
    assert state.finished_slots == 1 and state.total_failures == 0


def test_minimising_picks_the_smallest_as_best(store: Store) -> None:
    config = _config(CAMPAIGN + "objective: {metric: twi, direction: minimize}\n")
    cid = store.create_campaign("unit", CAMPAIGN, "h", "0").id
    for i, v in enumerate([0.5, 0.2, 0.9]):
        _trial(store, cid, i, "completed", v)
    assert slot_state(config, store.trials(cid)).best.index == 1


def test_running_rows_must_be_settled_first(store: Store) -> None:
    config = _config()
    cid = store.create_campaign("unit", CAMPAIGN, "h", "0").id
    store.begin_trial(cid, 0, 1.0, 20.0, None)
    with pytest.raises(RunFailed, match="still 'running'"):
        slot_state(config, store.trials(cid))
    assert len(store.settle_running(cid)) == 1
    assert slot_state(config, store.trials(cid)).retry is not None


# ---------------------------------------------------------------------------- resume rules


def test_resume_rules(store: Store) -> None:
    config = _config()
    with pytest.raises(UserInputError, match="no campaign named 'unit'"):
        open_campaign(store, config, CAMPAIGN, resume=True, extend=False, where="f.yaml")
    record = open_campaign(store, config, CAMPAIGN, resume=False, extend=False, where="f.yaml")
    with pytest.raises(UserInputError, match=r"already exists.*--resume"):
        open_campaign(store, config, CAMPAIGN, resume=False, extend=False, where="f.yaml")
    assert open_campaign(store, config, CAMPAIGN, resume=True, extend=False, where="f").id == (
        record.id
    )
    bigger = campaign_yaml(bare=True, budget={"max_trials": 20}, **UNIT)
    with pytest.raises(UserInputError, match=r"budget\.max_trials.*--extend"):
        open_campaign(store, _config(bigger), bigger, resume=True, extend=False, where="f")
    open_campaign(store, _config(bigger), bigger, resume=True, extend=True, where="f")
    assert store.get_campaign("unit").yaml_text == bigger
    moved = campaign_yaml(
        bare=True,
        budget={"max_trials": 20},
        **(UNIT | {"search_space": {"frequency": {"min": 0.1, "max": 1.2, "unit": "ratio"}}}),
    )
    with pytest.raises(UserInputError, match=r"search_space\.frequency\.max"):
        open_campaign(store, _config(moved), moved, resume=True, extend=True, where="f")


def test_log_file_lies_beside_the_database(tmp_path: Path) -> None:
    assert log_path_for(f"sqlite:///{tmp_path}/x/results.db", "c") == tmp_path / "x/results.log"
    assert log_path_for("sqlite://", "c") == Path("tentacle-c.log")


# ---------------------------------------------------------------------------- display


def test_eta_is_this_runs_mean_trial_time_times_the_trials_left() -> None:
    import time as _time

    p = Progress(campaign="c", objective="twi", total_trials=10, finished=4)
    p.finished_this_run = 2
    p.run_started = _time.monotonic() - 100.0
    assert p.eta_s == pytest.approx(6 * 100.0 / 2, rel=1e-3)  # 6 trials left, 50 s each


def test_plain_lines_when_not_a_terminal() -> None:
    stream = io.StringIO()
    p = Progress(campaign="dry", objective="twi", total_trials=16, finished=3)
    with CampaignDisplay(stream=stream) as display:
        assert not display.live  # a StringIO is not a TTY
        display.event("trial 3 completed: twi=0.41", p)
    line = stream.getvalue().strip()
    assert line.startswith("[dry 3/16 ") and line.endswith("] trial 3 completed: twi=0.41")


def test_live_panel_shows_what_the_issue_lists() -> None:
    stream = io.StringIO()
    p = Progress(campaign="dry", objective="twi", total_trials=16, finished=5, completed=4)
    p.current_index, p.current_setting = 5, "1.280 Hz (f/f0 0.400), 20.00 deg"
    p.last_scores = {"twi": 0.41, "tip_deflection": 0.2}
    p.best_index, p.best_value, p.best_setting = 2, 0.55, "1.1 Hz, 10 deg"
    p.rig_status, p.faults = "sim://dragonskin: tentacle-sim-fw 1.0", {"crc_errors": 3}
    console = Console(file=stream, width=120, force_terminal=False)
    console.print(CampaignDisplay(stream=stream, live=False).render(p))
    text = stream.getvalue()
    for expected in (
        "5 of 16",
        "ETA",
        "#5  1.280 Hz",
        "twi=0.41",
        "tip_deflection=0.2 deg",  # the campaign file's name, with its display unit
        "twi=0.55 at #2",
        "tentacle-sim-fw",
        "crc_errors=3",
    ):
        assert expected in text


# ---------------------------------------------------------------------------- failures


def test_only_estimator_and_metric_refusals_fail_a_trial() -> None:
    from drivers.errors import PortLostError, SafetyLimitError, StallError
    from orchestrator.campaign.runner import TrialRefused, _refusing, classify

    def refuse(_: object) -> None:
        raise ValueError("recording too short")

    with pytest.raises(TrialRefused, match="estimator: recording too short"):
        _refusing("estimator", refuse, None)
    refused = TrialRefused("metrics: no whole cycle")
    assert classify(refused).status == "failed"
    assert classify(refused).reason == "refused: metrics: no whole cycle"
    # A stall after data arrived is the trial's failure; a rig that answers nothing at all
    # (a command unanswered, no sample of the wave) is lost, not the setting's fault.
    assert classify(StallError("no frame for 2 s", samples_received=120)).status == "failed"
    assert classify(StallError("STATUS unanswered")).rig_lost
    assert classify(PortLostError("port gone")).rig_lost
    assert classify(SafetyLimitError("speed", 20.0, 10.0, "rad/s")).status == "abandoned"
    # A ValueError from anywhere else is a fault of the program: it is raised, not counted
    # against the failure budget as if the tentacle had misbehaved.
    with pytest.raises(ValueError, match="bug"):
        classify(ValueError("bug"))


def test_a_real_time_twin_waits_the_protocol_out_a_virtual_one_does_not(tmp_path: Path) -> None:
    """``realtime=1`` stands in for a tank: the settle before each wave is waited out on the
    wall clock (the trial lasts at least settle + its cycles' duration); on the virtual twin
    the same trial's device time is not waited for at all."""
    import os

    from orchestrator.campaign.runner import run_file

    seconds = {}
    for query in ("&realtime=1", ""):
        folder = tmp_path / (query.strip("&").replace("=", "") or "virtual")
        folder.mkdir()
        text = campaign_yaml(
            bare=True,
            name="waits",
            rig={"port": f"sim://dragonskin?seed=1{query}", "sample_rate_hz": 500},
            search_space={
                "frequency": {"min": 0.5, "max": 0.6, "unit": "ratio"},
                "amplitude_deg": {"values": [20]},
            },
            optimiser={"acquisition": "random", "seed": 1},
            protocol=DEFAULT["protocol"] | {"settle_s": 1.5, "measured_cycles": 2},
            budget={"max_trials": 1},
            database=f"sqlite:///{folder / 'r.db'}",
        )
        path = folder / "waits.yaml"
        path.write_text(text, encoding="utf-8")
        with open(os.devnull, "w") as sink:
            outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
        assert outcome.exit_code == 0, outcome.stop_reason
        with Store.open(f"sqlite:///{folder / 'r.db'}", readonly=True) as store:
            (trial,) = store.trials(store.get_campaign("waits").id)
        assert trial.started_at is not None and trial.finished_at is not None
        seconds[query] = (trial.finished_at - trial.started_at).total_seconds()
        cycles_s = 3 / trial.frequency_hz  # 1 warm-up + 2 measured cycles
    assert seconds["&realtime=1"] >= 1.5 + cycles_s  # settle, then the wave, in real time
    # Virtual: the settle is not waited for (what is left is the host's own work, which the
    # real-time trial did too).
    assert seconds[""] <= seconds["&realtime=1"] - 1.5
