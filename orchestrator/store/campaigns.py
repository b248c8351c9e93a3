"""The Store's campaign records: create, list, status, config history, leases, provenance."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from orchestrator.store import leases, schema
from orchestrator.store.errors import BadStatus, DuplicateCampaign
from orchestrator.store.models import (
    CAMPAIGN_STATUSES,
    Campaign,
    CampaignConfigVersion,
    CampaignProvenance,
    Trial,
)
from orchestrator.store.records import CampaignRecord, _campaign_record, utcnow
from orchestrator.store.sessions import StoreBase
from orchestrator.trial_state import CampaignStatus

if TYPE_CHECKING:
    from sqlalchemy.orm import Session


def _claim_campaign_lease(s: Session, campaign_id: int, owner: str, grace_s: float) -> leases.Lease:
    """The campaign-wide lease of a single-process run, inside the caller's write
    transaction: refused (LeaseHeld) while workers share the campaign (issue 18), else
    ``leases.claim``. The rule joins leases and workers, so it lives above both."""
    from orchestrator.store import workers

    if schema.reached(schema.current_revision(s.connection()), schema.WORKERS_REVISION):
        workers.refuse_live_workers(s, campaign_id)
    return leases.claim(s, campaign_id, owner, grace_s)


class CampaignStore(StoreBase):
    """Campaign rows and what hangs off them (not the trials)."""

    def create_campaign(
        self,
        name: str,
        yaml_text: str,
        config_hash: str,
        software_version: str,
        *,
        source_dir: str | None = None,
        estimator_hash: str | None = None,
        lease_owner: str | None = None,
        lease_grace_s: float = leases.DEFAULT_GRACE_S,
    ) -> CampaignRecord:
        """A new campaign (status 'created'); DuplicateCampaign if the name is taken.

        With ``lease_owner`` the campaign's lease is claimed in the same transaction (see
        ``claim_lease``), so no other process can run it between its creation and its start.
        """
        try:
            return self._create_campaign(
                name,
                yaml_text,
                config_hash,
                software_version,
                source_dir=source_dir,
                estimator_hash=estimator_hash,
                lease_owner=lease_owner,
                lease_grace_s=lease_grace_s,
            )
        except IntegrityError as exc:  # a concurrent creation won the unique name
            raise DuplicateCampaign(f"name: a campaign called {name!r} already exists") from exc

    def _create_campaign(
        self,
        name: str,
        yaml_text: str,
        config_hash: str,
        software_version: str,
        *,
        source_dir: str | None,
        estimator_hash: str | None,
        lease_owner: str | None,
        lease_grace_s: float,
    ) -> CampaignRecord:
        now = utcnow()
        with self.writing() as s:
            if s.scalar(select(Campaign.id).where(Campaign.name == name)) is not None:
                raise DuplicateCampaign(f"name: a campaign called {name!r} already exists")
            row = Campaign(
                name=name,
                yaml_text=yaml_text,
                config_hash=config_hash,
                software_version=software_version,
                status=CampaignStatus.CREATED.value,
                created_at=now,
                updated_at=now,
            )
            s.add(row)
            s.flush()
            s.add(
                CampaignConfigVersion(
                    campaign_id=row.id,
                    yaml_text=yaml_text,
                    config_hash=config_hash,
                    software_version=software_version,
                    reason="created",
                    created_at=now,
                )
            )
            if self._has_leases:
                s.add(
                    CampaignProvenance(
                        campaign_id=row.id, source_dir=source_dir, estimator_hash=estimator_hash
                    )
                )
            s.flush()
            if lease_owner is not None:
                self._fence = _claim_campaign_lease(s, row.id, lease_owner, lease_grace_s)
            return _campaign_record(row)

    def get_campaign(self, name: str) -> CampaignRecord | None:
        with self.reading() as s:
            row = s.scalar(select(Campaign).where(Campaign.name == name))
            return None if row is None else _campaign_record(row)

    def list_campaigns(self) -> list[CampaignRecord]:
        with self.reading() as s:
            rows = s.scalars(select(Campaign).order_by(Campaign.created_at, Campaign.id))
            return [_campaign_record(r) for r in rows]

    def campaign_summaries(self) -> list[dict[str, Any]]:
        """Per campaign: its record plus trial counts by status (one query)."""
        with self.reading() as s:
            counts: dict[int, dict[str, int]] = {}
            stmt = select(Trial.campaign_id, Trial.status, func.count()).group_by(
                Trial.campaign_id, Trial.status
            )
            for cid, status, n in s.execute(stmt):
                counts.setdefault(cid, {})[status] = n
            rows = s.scalars(select(Campaign).order_by(Campaign.created_at, Campaign.id))
            out: list[dict[str, Any]] = [
                {"campaign": _campaign_record(r), "counts": counts.get(r.id, {})} for r in rows
            ]
            for summary in out:
                lease = None
                if self._has_leases:
                    lease = leases.info(s, summary["campaign"].id)
                summary["lease"] = None if lease is None else lease.state
                self._add_workers(s, summary)
            return out

    def _add_workers(self, s: Session, summary: dict[str, Any]) -> None:
        """The campaign's workers (revision 0003 on; store/worker_views.py)."""
        from orchestrator.store import worker_views, workers

        found = []
        if schema.reached(self.revision, schema.WORKERS_REVISION):
            found = [worker_views.worker_json(w) for w in workers.states(s, summary["campaign"].id)]
        summary["workers"] = found
        summary["lease"] = worker_views.campaign_liveness(summary["lease"], found)

    def set_campaign_status(self, campaign_id: int, status: str, reason: str | None = None) -> None:
        if status not in CAMPAIGN_STATUSES:
            raise BadStatus(f"status: expected one of {CAMPAIGN_STATUSES}, got {status!r}")
        with self.writing() as s:
            row = self._campaign_row(s, campaign_id)
            row.status = CampaignStatus(status).value
            row.status_reason = reason
            row.updated_at = utcnow()

    def update_campaign_config(
        self,
        campaign_id: int,
        yaml_text: str,
        config_hash: str,
        software_version: str,
        reason: str = "extended",
    ) -> None:
        """Replace the campaign's YAML (after an allowed --extend), keeping the old in history."""
        with self.writing() as s:
            row = self._campaign_row(s, campaign_id)
            now = utcnow()
            row.yaml_text = yaml_text
            row.config_hash = config_hash
            row.updated_at = now
            s.add(
                CampaignConfigVersion(
                    campaign_id=campaign_id,
                    yaml_text=yaml_text,
                    config_hash=config_hash,
                    software_version=software_version,
                    reason=reason,
                    created_at=now,
                )
            )

    def config_history(self, campaign_id: int) -> list[dict[str, Any]]:
        with self.reading() as s:
            rows = s.scalars(
                select(CampaignConfigVersion)
                .where(CampaignConfigVersion.campaign_id == campaign_id)
                .order_by(CampaignConfigVersion.id)
            )
            return [
                {
                    "yaml_text": r.yaml_text,
                    "config_hash": r.config_hash,
                    "software_version": r.software_version,
                    "reason": r.reason,
                    "created_at": r.created_at,
                }
                for r in rows
            ]

    def claim_lease(
        self, campaign_id: int, owner: str, grace_s: float = leases.DEFAULT_GRACE_S
    ) -> leases.Lease:
        """Take the campaign's lease (leases.LeaseHeld if a live process holds it); from
        now on every write of this store checks it is still ours."""
        with self.writing(fenced=False) as s:
            self._campaign_row(s, campaign_id)
            lease = _claim_campaign_lease(s, campaign_id, owner, grace_s)
        self._fence = lease
        return lease

    def renew_lease(self, lease: leases.Lease) -> bool:
        with self.writing(fenced=False) as s:
            return leases.renew(s, lease)

    def release_lease(self, lease: leases.Lease) -> None:
        self._fence = None
        with self.writing(fenced=False) as s:
            leases.release(s, lease)

    def lease_info(self, campaign_id: int) -> leases.LeaseInfo | None:
        """The campaign's lease as readers see it (None before revision 0002 or never run)."""
        if not self._has_leases:
            return None
        with self.reading() as s:
            return leases.info(s, campaign_id)

    # ------------------------------------------------------------------ provenance

    def provenance(self, campaign_id: int) -> tuple[str | None, str | None]:
        """(the campaign file's folder, the estimator hash it scores with); Nones if unknown."""
        if not self._has_leases:
            return None, None
        with self.reading() as s:
            row = s.get(CampaignProvenance, campaign_id)
            return (None, None) if row is None else (row.source_dir, row.estimator_hash)

    def record_estimator(
        self, campaign_id: int, estimator_hash: str, reason: str | None = None
    ) -> None:
        """Set the campaign's estimator hash; with ``reason`` (an allowed change) also add a
        line to its config history, so the change is on record."""
        with self.writing() as s:
            row = self._campaign_row(s, campaign_id)
            prov = s.get(CampaignProvenance, campaign_id)
            if prov is None:
                s.add(CampaignProvenance(campaign_id=campaign_id, estimator_hash=estimator_hash))
            else:
                prov.estimator_hash = estimator_hash
            if reason is not None:
                now = utcnow()
                row.updated_at = now
                s.add(
                    CampaignConfigVersion(
                        campaign_id=campaign_id,
                        yaml_text=row.yaml_text,
                        config_hash=row.config_hash,
                        software_version=row.software_version,
                        reason=reason[:200],
                        created_at=now,
                    )
                )
