"""The seams of the campaign loop: what it needs from a rig, an estimator and a proposer.

Small ``@runtime_checkable`` Protocols after bluesky's ``protocols.py``: each names only what
the runner calls, so a type checker (and a reader's go-to-definition) follows a trial across
the package boundaries, and a test double or a second rig driver only has to provide these
members. Torch-free and numpy-free at run time: the concrete types (``drivers.rig.SerialRig``,
``estimators.estimator.FrozenEstimator``, ``orchestrator.optimiser.Proposer``) are not
imported here.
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
class Rig(Protocol):
    """A connected rig (``drivers.rig.SerialRig``): the plan's steps plus what the runner
    needs to announce, park, check and reconnect it."""

    calibration: RigCalibration

    @property
    def identity(self) -> Identity | None: ...

    def tare(self, trial_index: int = 0) -> object: ...

    def run(
        self,
        waveform: Waveform,
        *,
        trial_index: int,
        abort_check: Callable[[], None] | None = None,
    ) -> Recording: ...

    def park(self) -> None: ...

    def status(self) -> DeviceStatus: ...

    def reconnect(self) -> None: ...

    def close(self) -> None: ...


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


__all__ = ["Estimator", "Proposer", "Rig"]
