"""The monitor's view of the registry: read vehicles, links and certificates; write measured links.

:class:`SqlRegistry` reads through the registry's SQLAlchemy models (one
read-only unit of work per load, after the first only what the registry's
change feed names since the last one) and writes measured link statistics in one
statement per round (:func:`utm.registry.links.insert_measured_links`).  Unlike certification, the
monitor must tolerate incomplete vehicles (they are tracked and flagged
``uncertified``), so it reads rows directly instead of
:func:`utm.registry.certification.load_fleet`, which refuses them.
:class:`StaticRegistry` is the in-memory twin for tests and replay.
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Sequence
from typing import Protocol

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session, sessionmaker

from utm.core import separation_core
from utm.errors import UtmError
from utm.monitor.linkcheck import LinkReportRecord
from utm.monitor.snapshot import CertificateRecord, RegistrySnapshot, VehicleParams
from utm.registry import changes
from utm.registry.db import unit_of_work
from utm.registry.links import insert_measured_links, measured_link_values
from utm.registry.models import Certificate, LinkStatistics, Vehicle

__all__ = ["RegistryPort", "SqlRegistry", "StaticRegistry", "ns_of"]

logger = logging.getLogger(__name__)


def ns_of(t: dt.datetime) -> int:
    """Aware datetime -> ns since the Unix epoch."""
    delta = t - dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


class RegistryPort(Protocol):
    """What the monitor needs from a registry."""

    def load(self, now_ns: int) -> RegistrySnapshot: ...

    def record_links(self, reports: Sequence[LinkReportRecord], source: str) -> int: ...


class StaticRegistry:
    """A fixed snapshot; measured links are kept in memory (tests, replay)."""

    def __init__(self, snapshot: RegistrySnapshot) -> None:
        self.snapshot = snapshot
        self.recorded: list[LinkReportRecord] = []

    def load(self, now_ns: int) -> RegistrySnapshot:
        return self.snapshot

    def record_links(self, reports: Sequence[LinkReportRecord], source: str) -> int:
        known = {v.vehicle_id for v in self.snapshot.vehicles}
        kept = [r for r in reports if r.vehicle_id in known]
        self.recorded.extend(kept)
        return len(kept)


class SqlRegistry:
    """:class:`RegistryPort` over the registry database, read incrementally.

    The first :meth:`load` reads every live vehicle, its latest declared link and every
    valid, unexpired certificate; later ones read only what the change feed
    (:mod:`utm.registry.changes`) names since the version last applied: the changed
    vehicles, and the certificates naming a vehicle whose certificates changed.  The
    result is the snapshot a full read would give.  A full read is done again every
    ``full_every`` loads (a net under writes that bypass the sessions, e.g. SQL by hand)
    and when more than ``max_changes`` feed rows are waiting.  ``incremental=False``
    reads in full every time.
    """

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        incremental: bool = True,
        full_every: int = 120,
        max_changes: int = 10_000,
    ) -> None:
        self.sessions = sessions
        self.incremental = incremental
        self.full_every = full_every
        self.max_changes = max_changes
        self.full_loads = 0
        """Loads that read the whole registry (for tests and metrics)."""
        self.incremental_loads = 0
        """Loads that read only the changes."""
        self._version: int | None = None
        self._since_full = 0
        self._vehicles: dict[str, VehicleParams] = {}
        self._certs: dict[str, CertificateRecord] = {}
        self._next_expiry = 0
        self._snapshot: RegistrySnapshot | None = None

    def load(self, now_ns: int) -> RegistrySnapshot:
        """Live vehicles with their latest declared links, and every valid, unexpired certificate."""
        now = dt.datetime.fromtimestamp(now_ns / 1e9, tz=dt.UTC)
        changed = False
        with unit_of_work(self.sessions) as session:
            feed = None
            if self.incremental and self._version is not None and self._since_full < self.full_every:
                feed = changes.since(session, self._version, limit=self.max_changes)
            if feed is None:
                self._full(session, now)
                changed = True
            else:
                self._since_full += 1
                self.incremental_loads += 1
                if not feed.empty:
                    self._apply(session, feed, now)
                    changed = True
                self._version = feed.version
        if now_ns >= self._next_expiry and self._certs:
            kept = {k: c for k, c in self._certs.items() if _until(c) > now_ns}
            changed = changed or len(kept) != len(self._certs)
            self._certs = kept
            self._next_expiry = min((_until(c) for c in kept.values()), default=0)
        if changed or self._snapshot is None:
            self._snapshot = self._build()
        return self._snapshot

    def _full(self, session: Session, now: dt.datetime) -> None:
        self._version = changes.head(session)  # first: what is read next includes at least this
        self._since_full = 0
        self.full_loads += 1
        vehicles = list(session.scalars(select(Vehicle).where(Vehicle.deleted_at.is_(None))))
        links = self._links(session, None)
        self._vehicles = {v.id: _vehicle(v, links.get(v.id)) for v in vehicles}
        certs = session.scalars(select(Certificate).where(Certificate.status == "valid", Certificate.expires_at > now))
        self._certs = {c.id: _certificate(c) for c in certs}
        self._next_expiry = min((_until(c) for c in self._certs.values()), default=0)

    def _apply(self, session: Session, feed: changes.ChangeSet, now: dt.datetime) -> None:
        if feed.vehicles:
            ids = list(feed.vehicles)
            rows = {
                v.id: v
                for v in session.scalars(select(Vehicle).where(Vehicle.id.in_(ids), Vehicle.deleted_at.is_(None)))
            }
            links = self._links(session, ids)
            for vid in ids:
                row = rows.get(vid)
                if row is None:
                    self._vehicles.pop(vid, None)  # deleted (or never committed)
                else:
                    self._vehicles[vid] = _vehicle(row, links.get(vid))
        if feed.certificates:
            ids = list(feed.certificates)
            named = feed.certificates
            self._certs = {
                k: c for k, c in self._certs.items() if c.ownship_id not in named and c.obstacle_id not in named
            }
            stmt = select(Certificate).where(
                Certificate.status == "valid",
                Certificate.expires_at > now,
                or_(Certificate.ownship_id.in_(ids), Certificate.obstacle_id.in_(ids)),
            )
            for c in session.scalars(stmt):
                self._certs[c.id] = _certificate(c)
            self._next_expiry = min((_until(c) for c in self._certs.values()), default=0)

    @staticmethod
    def _links(session: Session, ids: list[str] | None) -> dict[str, LinkStatistics]:
        latest = select(func.max(LinkStatistics.id)).where(LinkStatistics.origin == "declared")
        if ids is not None:
            latest = latest.where(LinkStatistics.vehicle_id.in_(ids))
        sub = latest.group_by(LinkStatistics.vehicle_id).scalar_subquery()
        return {r.vehicle_id: r for r in session.scalars(select(LinkStatistics).where(LinkStatistics.id.in_(sub)))}

    def _build(self) -> RegistrySnapshot:
        vehicles = tuple(self._vehicles[k] for k in sorted(self._vehicles))
        records = tuple(self._certs[k] for k in sorted(self._certs))
        version = f"{self._version}:{len(vehicles)}:{len(records)}:{self._next_expiry}"
        return RegistrySnapshot(vehicles=vehicles, certificates=records, version=version)

    def record_links(self, reports: Sequence[LinkReportRecord], source: str) -> int:
        """Append one measured row per registered broadcaster, in one ``INSERT``; returns how many were written.

        A report whose values the registry refuses is logged and left out; the others are written.
        """
        rows = []
        with unit_of_work(self.sessions) as session:
            registered = set(session.scalars(select(Vehicle.id).where(Vehicle.deleted_at.is_(None))))
            for r in reports:
                if r.vehicle_id not in registered:
                    continue
                try:
                    rows.append(
                        measured_link_values(
                            vehicle_id=r.vehicle_id,
                            source=source,
                            observed_at=dt.datetime.fromtimestamp(r.measured_at_ns / 1e9, tz=dt.UTC),
                            samples=r.samples,
                            loss_rate=None if r.loss_rate is None else min(1.0, max(0.0, r.loss_rate)),
                            # the registry stores delays >= 0; a negative one only says the clocks disagree
                            delay_p50=_nonneg(r.delay_p50_s),
                            delay_p99=_nonneg(r.delay_p99_s),
                            delay_max=_nonneg(r.delay_max_s),
                            interval_mean=_nonneg(r.interval_mean_s),
                            # the monitor sees the wire: receive minus send_time_ns, gaps in seq
                            measured_by="monitor",
                            delay_basis="send_time",
                            loss_basis="wire_seq",
                        )
                    )
                except UtmError as exc:
                    logger.warning("measured link of %s not recorded: %s", r.vehicle_id, exc)
            return insert_measured_links(session, rows)


def _until(c: CertificateRecord) -> int:
    """When ``c`` stops being in force (ns); a record without an end never does."""
    return c.valid_until_ns if c.valid_until_ns is not None else 2**63 - 1


def _nonneg(x: float | None) -> float | None:
    return None if x is None else max(0.0, x)


def _vehicle(v: Vehicle, link: LinkStatistics | None) -> VehicleParams:
    uav = v.kind == "uav"
    return VehicleParams(
        vehicle_id=v.id,
        is_uav=uav,
        radius=v.r_m if uav else v.r_o,
        l=v.l if uav else None,
        v_m=v.v_m if uav else None,
        b=v.b if uav else None,
        v_b=v.v_b if uav else None,
        v_o=None if uav else v.v_o,
        T_s=link.T_s if link else None,
        tau_dm=link.tau_dm if link else None,
        theta_m=link.theta_m if link else None,
        b_o=link.b_o if link else None,
        v_bo=link.v_bo if link else None,
        operator_id=v.operator_id,
    )


def _opt(value: float | None) -> float | None:
    return None if value is None else float(value)


def _certificate(c: Certificate) -> CertificateRecord:
    """The monitor's record of a certificate row, with the inputs of Theorem A' and formula 2's bounds.

    ``S`` comes from the inputs' ``r_m``, ``r_o`` and the row's ``r_v``;
    ``v_o`` is the row's ``v_o`` (the filtered-rate bound the certificate
    used).  ``n_max``, ``age_bound_s`` and ``run_probability_per_hour`` are
    the row's ``n_max``, ``age_bound`` and ``run_probability`` (NULL for formula 1).
    """
    inputs = c.inputs
    have = all(k in inputs for k in ("r_m", "r_o", "v_m", "b", "b_o"))
    S = float(separation_core(float(inputs["r_m"]), float(inputs["r_o"]), float(c.r_v))) if have else None
    return CertificateRecord(
        certificate_id=c.id,
        ownship_id=c.ownship_id,
        obstacle_id=c.obstacle_id,
        r_s=float(c.r_s),
        r_o=float(inputs.get("r_o", c.r_s_plus_r_o - c.r_s)),
        T_s=float(inputs["T_s"]),
        tau_dm=float(inputs["tau_dm"]),
        theta_m=float(inputs["theta_m"]),
        valid_from_ns=ns_of(c.issued_at),
        valid_until_ns=ns_of(c.expires_at),
        revoked=False,
        formula_name=str(c.formula_name),
        S=S,
        b=_opt(inputs.get("b")),
        b_o=_opt(inputs.get("b_o")),
        v_m=_opt(inputs.get("v_m")),
        v_o=_opt(c.v_o),
        n_max=None if c.n_max is None else int(c.n_max),
        age_bound_s=_opt(c.age_bound),
        run_probability_per_hour=_opt(c.run_probability),
        v_bo=_opt(inputs.get("v_bo")),
        uncertainty_policy=_policy(inputs.get("uncertainty_policy")),
    )


def _policy(value: object) -> str | None:
    return value if isinstance(value, str) and 0 < len(value) <= 100 else None
