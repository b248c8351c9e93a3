"""The Store's trial writes: begin an attempt, close it with its results, mark, settle.

A trial's row, its scores and its raw blobs are written in one transaction: either all of
it is there, or none. Statuses are :class:`~orchestrator.trial_state.TrialStatus` values
(stored as their strings).
"""

from __future__ import annotations

import math
from typing import Any

from numpy.typing import NDArray
from sqlalchemy import func, select

from orchestrator.store.blobs import split_arrays
from orchestrator.store.claims import TrialFence
from orchestrator.store.errors import BadStatus
from orchestrator.store.models import Blob, Rescore, Trial
from orchestrator.store.records import _as_dict, _float, utcnow
from orchestrator.store.researcher import take_queued
from orchestrator.store.sessions import StoreBase
from orchestrator.store.trial_columns import (
    TrialColumns,
    add_quality,
    add_recording,
    add_scores,
    add_shape,
    add_truth,
    encode_blobs,
    new_trial_row,
    scalars_json,
    score_columns,
    write_blobs,
)
from orchestrator.store.trial_status import write_status
from orchestrator.trial_state import (
    FINAL_STATUSES,
    FINAL_VALUES,
    OPEN_STATUSES,
    TrialStatus,
    check_transition,
    trial_status,
)


def _final(status: str) -> TrialStatus:
    """``status`` as a final TrialStatus, else BadStatus naming the allowed ones."""
    if status not in FINAL_STATUSES:
        raise BadStatus(f"status: expected one of {FINAL_VALUES}, got {status!r}")
    return TrialStatus(status)


def _results(
    recording: Any, shape: Any, scores: Any, truth: Any, quality: Any
) -> tuple[TrialColumns, float | None]:
    """Every column and blob of a trial's results; the recording's own duration."""
    cols = TrialColumns()
    duration = None
    if recording is not None:
        rec_quality, rec_truth, duration = add_recording(cols, recording)
        quality = quality if quality is not None else rec_quality
        truth = truth if truth is not None else rec_truth
    if shape is not None:
        add_shape(cols, shape)
    if truth is not None:
        add_truth(cols, truth)
    if scores is not None:
        add_scores(cols, scores)
    if quality is not None:
        add_quality(cols, quality)
    return cols, duration


class TrialStore(StoreBase):
    """The writer's side of trials (one writer: the running campaign)."""

    def _trial_fence(self, trial_id: int) -> TrialFence | None:
        """The lease this Store's worker holds on ``trial_id`` (its status write is fenced)."""
        held = (f for f in self.fences if isinstance(f, TrialFence))
        return next((f for f in held if f.claim.trial_id == trial_id), None)

    def begin_trial(
        self,
        campaign_id: int,
        index: int,
        frequency_hz: float,
        amplitude_deg: float,
        ratio: float | None,
        proposal: Any = None,
        *,
        offset_deg: float = 0.0,
        attempt: int | None = None,
        status: str = TrialStatus.RUNNING,
    ) -> int:
        """Insert a trial (status 'running' by default) and return its id.

        ``attempt`` defaults to one more than the attempts already stored for this index,
        so re-running an interrupted or failed trial keeps its index. ``proposal`` is the
        optimiser's details (a mapping or a dataclass): its phase, acquisition value,
        posterior mean/std, over-exploitation retries, fit and generation seconds go to
        columns, the whole of it to ``proposal_json``.
        """
        first = check_transition(None, status)  # refused before anything is written
        for name, value in (("frequency_hz", frequency_hz), ("amplitude_deg", amplitude_deg)):
            if not math.isfinite(float(value)):
                raise ValueError(f"{name}: must be finite, got {value!r}")
        details = _as_dict(proposal)
        with self.writing() as s:
            self._campaign_row(s, campaign_id)
            if attempt is None:
                last = s.scalar(
                    select(func.max(Trial.attempt)).where(
                        Trial.campaign_id == campaign_id, Trial.index == index
                    )
                )
                attempt = (last or 0) + 1
            started = utcnow() if first is TrialStatus.RUNNING else None
            row = new_trial_row(
                campaign_id,
                index,
                attempt,
                frequency_hz,
                amplitude_deg,
                ratio,
                offset_deg,
                details,
                started,
            )
            write_status(s, row, first)
            s.add(row)
            s.flush()
            take_queued(s, details, row.id)  # an enqueued setting: taken by this trial
            return row.id

    def finish_trial(
        self,
        trial_id: int,
        status: str,
        *,
        reason: str | None = None,
        recording: Any = None,
        shape: Any = None,
        scores: Any = None,
        truth: Any = None,
        objective: float | None = None,
        quality: Any = None,
        estimator_hash: str | None = None,
        duration_seconds: float | None = None,
        wall_seconds: float | None = None,
    ) -> None:
        """Close a trial: status, scores, truth, fault counts and all blobs in ONE transaction.

        ``recording`` (drivers.recording.Recording) is stored as ``recording.<field>`` blobs
        plus its metadata; its ``quality`` and ``truth`` are used when those arguments are
        None. ``shape`` (estimators.types.ShapeSeries) becomes ``shape.<field>`` blobs.
        ``truth`` may be a GroundTruth or a mapping with twi, tip_deflection_rad,
        thrust_mean_n. If anything fails, nothing of it is written.

        Raises:
            BadStatus: ``status`` is not final. TrialClosed: the trial is closed already.
            ValueError: a completed trial's objective is not finite.
        """
        final = _final(status)
        completed = final is TrialStatus.COMPLETED
        if completed and objective is not None and not math.isfinite(objective):
            # Stored as NULL it would make a "completed" trial the campaign cannot resume from.
            raise ValueError(
                f"objective: a completed trial needs a finite value, got {objective!r}"
            )
        # Build everything before touching the session, then write it in one go.
        cols, recorded_s = _results(recording, shape, scores, truth, quality)
        if duration_seconds is None:
            duration_seconds = recorded_s
        encoded = encode_blobs(cols.blobs)
        tries = 0

        def write() -> None:
            nonlocal tries, wall_seconds
            tries += 1
            with self.writing() as s:
                row = self._trial_row(s, trial_id)
                if tries > 1 and row.status == final:
                    return  # the try an outage cut off had committed after all
                write_status(s, row, final, reason, fence=self._trial_fence(trial_id))
                row.objective = _float(objective)
                row.estimator_hash = estimator_hash
                row.duration_seconds = _float(duration_seconds)
                if wall_seconds is None and row.started_at and row.finished_at:
                    wall_seconds = (row.finished_at - row.started_at).total_seconds()
                row.wall_seconds = _float(wall_seconds)
                for name, value in cols.values.items():
                    setattr(row, name, value)
                write_blobs(s, trial_id, encoded)

        # The measured data stays here, in memory, until the database takes it.
        self._whole_write(write, f"close trial id {trial_id}")

    def mark_trial(self, trial_id: int, status: str, reason: str) -> None:
        """Set a trial's status and reason (e.g. 'interrupted'), without results."""
        trial_status(status)  # an unknown status is refused before the trial is looked up
        with self.writing() as s:
            row = self._trial_row(s, trial_id)
            write_status(s, row, status, reason, fence=self._trial_fence(trial_id))

    def start_trial(self, trial_id: int) -> None:
        """A proposed trial (it waited for an approval) starts: running from now."""
        with self.writing() as s:
            row = self._trial_row(s, trial_id)
            write_status(s, row, TrialStatus.RUNNING, fence=self._trial_fence(trial_id))
            row.started_at = utcnow()

    def settle_running(
        self, campaign_id: int, reason: str = "found running at start-up"
    ) -> list[int]:
        """Mark every 'running' or 'proposed' trial of a campaign interrupted; their ids."""
        with self.writing() as s:
            rows = s.scalars(
                select(Trial)
                .where(Trial.campaign_id == campaign_id, Trial.status.in_(OPEN_STATUSES))
                .order_by(Trial.index, Trial.attempt)
            ).all()
            now = utcnow()
            for row in rows:
                write_status(s, row, TrialStatus.INTERRUPTED, reason, now=now)
            return [row.id for row in rows]

    def add_rescore(
        self,
        trial_id: int,
        estimator_hash: str,
        estimator_name: str,
        *,
        scores: Any,
        objective: float | None = None,
        shape: Any = None,
    ) -> int:
        """Store scores from another estimator beside the trial's originals (never over them).

        Re-scoring with the same estimator replaces that estimator's earlier rescore only.
        """
        blobs: dict[str, NDArray[Any]] = {}
        prefix = f"rescore.{estimator_hash[:16]}"
        if shape is not None:
            arrays, _meta = split_arrays(shape, f"{prefix}.shape")
            blobs.update(arrays)
        encoded = encode_blobs(blobs)
        # A rescore keeps the estimator's metrics; the robot's swimming speed, from the
        # position channel, is the trial's own (no rescores column).
        cols = {k: v for k, v in score_columns(scores).items() if hasattr(Rescore, k)}
        with self.writing() as s:
            self._trial_row(s, trial_id)
            old = s.scalar(
                select(Rescore).where(
                    Rescore.trial_id == trial_id, Rescore.estimator_hash == estimator_hash
                )
            )
            if old is not None:
                s.delete(old)
                for b in s.scalars(
                    select(Blob).where(
                        Blob.trial_id == trial_id, Blob.name.startswith(prefix + ".")
                    )
                ):
                    s.delete(b)
                s.flush()
            row = Rescore(
                trial_id=trial_id,
                estimator_hash=estimator_hash,
                estimator_name=estimator_name,
                objective=_float(objective),
                scores_json=scalars_json(scores),
                created_at=utcnow(),
                **cols,
            )
            s.add(row)
            write_blobs(s, trial_id, encoded)
            s.flush()
            return row.id
