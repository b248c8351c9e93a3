"""The seams of the campaign loop: what it needs from a rig, an estimator and a proposer.

Small ``@runtime_checkable`` Protocols after bluesky's ``protocols.py``. A rig's are one
capability each (``Tares``, ``PlaysWaves``, ``Parks``, ``Identifies``, ...), so a function
annotates with the capability it uses; ``RunsTrials`` is what a trial's plan needs and
``Rig`` the whole connected rig. Each names only what the runner calls, so a type checker
(and a reader's go-to-definition) follows a trial across the package boundaries, and a test
double or a second rig driver only has to provide these members. Torch-free and numpy-free
at run time: the concrete types (``drivers.rig.SerialRig``, ``estimators.estimator
.FrozenEstimator``, ``orchestrator.optimiser.Proposer``) are not imported here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from drivers.calibration import RigCalibration
    from drivers.protocol import DeviceStatus, Identity
    from drivers.recording import Recording
    from drivers.waveform import Waveform
    from estimators.types import RecordingLike, ShapeSeries
    from orchestrator.optimiser.space import Setting
    from orchestrator.optimiser.types import Observation, Proposal


@runtime_checkable
class Tares(Protocol):
    """Zeroes the load cell with the tentacle at rest (the plan's ``Tare`` step)."""

    def tare(self, trial_index: int = 0) -> object: ...


@runtime_checkable
class PlaysWaves(Protocol):
    """Plays a waveform and returns what was recorded (the plan's ``RunWaveform`` step).

    ``trial_index`` seeds the simulated physics of trial k; ``abort_check`` is polled
    mid-wave and stops the wave by raising.
    """

    def run(
        self,
        waveform: Waveform,
        *,
        trial_index: int,
        abort_check: Callable[[], None] | None = None,
    ) -> Recording: ...


@runtime_checkable
class Parks(Protocol):
    """Brings the servo to neutral and holds it there (every exit path calls it)."""

    def park(self) -> None: ...


@runtime_checkable
class Identifies(Protocol):
    """Answers IDENTIFY: ``identity`` is the last answer (None before the first)."""

    @property
    def identity(self) -> Identity | None: ...

    def identify(self) -> Identity: ...


@runtime_checkable
class ReportsStatus(Protocol):
    """Reports the device's status, read against its calibration (e.g. where the servo is)."""

    calibration: RigCalibration

    def status(self) -> DeviceStatus: ...


@runtime_checkable
class Reconnects(Protocol):
    """Reopens a lost port and checks it is the same rig."""

    def reconnect(self) -> None: ...


@runtime_checkable
class Closes(Protocol):
    """Releases the port (idempotent)."""

    def close(self) -> None: ...


@runtime_checkable
class RunsTrials(Tares, PlaysWaves, Parks, Protocol):
    """What a trial's plan needs from a rig (``orchestrator.campaign.plan.execute``)."""


@runtime_checkable
class Rig(RunsTrials, Identifies, ReportsStatus, Reconnects, Closes, Protocol):
    """A connected rig (``drivers.rig.SerialRig``): a trial's steps plus what the run needs
    to announce, check, reconnect and close it (``orchestrator.campaign.rig_session``)."""


@runtime_checkable
class Estimator(Protocol):
    """A frozen shape estimator (``estimators.estimator.FrozenEstimator``)."""

    @property
    def content_hash(self) -> str: ...

    @property
    def min_steps(self) -> int: ...

    @property
    def sample_rate_hz(self) -> float: ...

    def estimate(self, recording: RecordingLike) -> ShapeSeries: ...


@runtime_checkable
class Proposer(Protocol):
    """The optimiser (``orchestrator.optimiser.Proposer``): the next setting as a pure
    function of the history and the stored warm start; ``SearchExhausted`` when a finite
    plan has nothing left."""

    def propose(
        self,
        history: Sequence[Observation],
        warm_start: dict[str, Any] | None = None,
        pending: Sequence[Setting] = (),
    ) -> Proposal: ...


__all__ = [
    "Closes",
    "Estimator",
    "Identifies",
    "Parks",
    "PlaysWaves",
    "Proposer",
    "Reconnects",
    "ReportsStatus",
    "Rig",
    "RunsTrials",
    "Tares",
]
