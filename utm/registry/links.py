"""Link statistics of a broadcaster: declared by its operator, measured by the monitor.

The history is append-only.  The *current declaration* of a vehicle is its
latest declared row (highest id); certification uses it.  Declaring a link
supersedes every valid certificate whose **obstacle** is this broadcaster
(those are the certificates that used its link).  Measured rows never
supersede anything: they are evidence to compare with the declaration.
Repositories never commit.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from typing import Any, TypedDict

from sqlalchemy import insert, select
from sqlalchemy.orm import Session
from typing_extensions import Unpack

from utm.errors import DomainError, NotFoundError
from utm.registry._common import check_number, now_utc, paginate
from utm.registry.certificates import supersede_for_vehicle
from utm.registry.models import DELAY_BASES, LINK_ORIGINS, LOSS_BASES, MEASURERS, LinkStatistics
from utm.registry.vehicles import get_vehicle
from utm.wire.uncertainty import POLICY, UncertaintyPolicy

__all__ = [
    "MEASURED_FIELDS",
    "MeasuredLink",
    "current_declared_link",
    "declare_link",
    "declare_link_from_accuracy",
    "get_link",
    "insert_measured_links",
    "list_links",
    "measured_link_values",
    "record_measured_link",
]

MEASURED_FIELDS = ("samples", "loss_rate", "delay_p50", "delay_p99", "delay_max", "interval_mean")
"""What only a measurement has: sample count, loss rate, delay quantiles (s), mean interval (s)."""


def _check_source(source: str) -> str:
    if not isinstance(source, str) or not source.strip() or len(source) > 200:
        raise DomainError("source", "must name who or what wrote the statistics (1-200 characters)")
    return source


def _check_choice(field: str, value: str | None, allowed: tuple[str, ...]) -> str | None:
    if value is not None and value not in allowed:
        raise DomainError(field, f"must be one of {', '.join(allowed)}, got {value!r}")
    return value


def _check_policy(policy: str | None) -> str | None:
    if policy is not None and (not isinstance(policy, str) or "@" not in policy or len(policy) > 100):
        raise DomainError(
            "uncertainty_policy", f"must name a policy as name@version (<= 100 characters), got {policy!r}"
        )
    return policy


def _link_values(T_s: Any, tau_dm: Any, theta_m: Any, b_o: Any, v_bo: Any) -> dict[str, float | None]:
    return {
        "T_s": None if T_s is None else check_number("T_s", T_s, positive=True),
        "tau_dm": None if tau_dm is None else check_number("tau_dm", tau_dm),
        "theta_m": None if theta_m is None else check_number("theta_m", theta_m, below_one=True),
        "b_o": None if b_o is None else check_number("b_o", b_o),
        "v_bo": None if v_bo is None else check_number("v_bo", v_bo),
    }


def declare_link(
    session: Session,
    *,
    vehicle_id: str,
    T_s: float,
    tau_dm: float,
    theta_m: float,
    b_o: float,
    v_bo: float,
    source: str,
    observed_at: dt.datetime | None = None,
    now: dt.datetime | None = None,
    uncertainty_policy: str | None = None,
) -> LinkStatistics:
    """Append a declaration of ``vehicle_id``'s link and supersede the certificates that used the old one.

    ``T_s`` (s, > 0), ``tau_dm`` (s), ``theta_m`` in ``[0, 1)``, ``b_o``
    (m), ``v_bo`` (m/s) as in Assumption 2 of the paper; all required.
    ``observed_at`` defaults to ``now``.  ``uncertainty_policy``
    (``name@version``, :data:`utm.wire.uncertainty.POLICY_ID`) says that
    ``b_o``/``v_bo`` were derived from a source's accuracy figures under
    that policy rather than declared as hard bounds; every certificate built
    on the row then names it.
    """
    vehicle = get_vehicle(session, vehicle_id=vehicle_id)
    policy = _check_policy(uncertainty_policy)
    values = _link_values(T_s, tau_dm, theta_m, b_o, v_bo)
    for name, value in values.items():
        if value is None:
            raise DomainError(name, "is required in a declaration")
    t = now_utc(now)
    row = LinkStatistics(
        vehicle_id=vehicle.id,
        origin="declared",
        observed_at=now_utc(observed_at, field="observed_at") if observed_at else t,
        source=_check_source(source),
        created_at=t,
        uncertainty_policy=policy,
        **values,
    )
    session.add(row)
    session.flush()
    supersede_for_vehicle(
        session,
        vehicle_id=vehicle.id,
        now=t,
        reason=f"link of {vehicle.id} declared anew (link statistics {row.id})",
        as_ownship=False,
    )
    return row


def declare_link_from_accuracy(
    session: Session,
    *,
    vehicle_id: str,
    accuracy_h: str | None,
    speed_accuracy: str | None,
    T_s: float,
    tau_dm: float,
    theta_m: float,
    source: str,
    accuracy_v: str | None = None,
    policy: UncertaintyPolicy = POLICY,
    now: dt.datetime | None = None,
) -> LinkStatistics:
    """Declare a link whose ``b_o``/``v_bo`` come from the broadcaster's own accuracy categories, under ``policy``.

    For a broadcaster nobody declared (a crewed aircraft on ADS-B, a drone
    seen on Remote ID): ``b_o = policy.position_bound(accuracy_h,
    accuracy_v)``, ``v_bo = policy.rate_bound(speed_accuracy)``
    (:mod:`utm.wire.uncertainty`), and the row names the policy, so every
    certificate built on it does.  An unknown or open-ended category is a
    :class:`DomainError` naming it (nothing is written).  When the current
    declaration already holds the same numbers under the same policy nothing
    is appended, so a bridge may call this at every update without
    superseding certificates.
    """
    b_o = policy.position_bound(accuracy_h, accuracy_v)
    v_bo = policy.rate_bound(speed_accuracy)
    current = current_declared_link(session, vehicle_id=vehicle_id)
    if current is not None and current.uncertainty_policy == policy.id:
        same = (current.T_s, current.tau_dm, current.theta_m, current.b_o, current.v_bo)
        if same == (T_s, tau_dm, theta_m, b_o, v_bo):
            return current
    return declare_link(
        session,
        vehicle_id=vehicle_id,
        T_s=T_s,
        tau_dm=tau_dm,
        theta_m=theta_m,
        b_o=b_o,
        v_bo=v_bo,
        source=source,
        now=now,
        uncertainty_policy=policy.id,
    )


class _MeasuredLinkValues(TypedDict, total=False):
    T_s: float | None
    tau_dm: float | None
    theta_m: float | None
    b_o: float | None
    v_bo: float | None
    samples: int | None
    loss_rate: float | None
    delay_p50: float | None
    delay_p99: float | None
    delay_max: float | None
    interval_mean: float | None
    measured_by: str | None
    delay_basis: str | None
    loss_basis: str | None
    now: dt.datetime | None


class MeasuredLink(_MeasuredLinkValues):
    """What a measured row says (the keyword arguments of :func:`record_measured_link`); SI units, times UTC.

    ``vehicle_id``, ``source`` and ``observed_at`` are required, the rest optional (``None``: not measured).
    """

    vehicle_id: str
    source: str
    observed_at: dt.datetime


def record_measured_link(session: Session, **link: Unpack[MeasuredLink]) -> LinkStatistics:
    """Append what was measured of ``vehicle_id``'s link; supersedes nothing.

    Fields it cannot measure stay ``None``.  ``samples`` is the number of
    packets in the window, ``loss_rate`` the fraction lost in ``[0, 1]``,
    delays and ``interval_mean`` in seconds.  Provenance (``None``: not
    said): ``measured_by`` is ``monitor`` or ``bridge``; ``delay_basis`` is
    what the delays are arrival minus (``source_time``: the source's own time
    stamps; ``receive_time``: the bridge's receive time, because the source
    has none, so the delays miss the source-to-bridge part; ``send_time``:
    the wire's ``send_time_ns`` as put); ``loss_basis`` whose sequence
    numbers the loss counts (``source_seq`` or ``wire_seq``).  Delays given
    with no ``delay_basis``, or a loss with no ``loss_basis``, are refused
    once ``measured_by`` is given: a measurement that says who took it says
    what it is relative to.
    """
    link["vehicle_id"] = get_vehicle(session, vehicle_id=link["vehicle_id"], include_deleted=True).id
    row = LinkStatistics(**measured_link_values(**link))
    session.add(row)
    session.flush()
    return row


def measured_link_values(**link: Unpack[MeasuredLink]) -> dict[str, Any]:
    """The checked column values of a measured row, as :func:`record_measured_link` checks them (raises
    :class:`~utm.errors.DomainError`); ``vehicle_id`` is not looked up: :func:`insert_measured_links` takes
    rows of vehicles the caller knows are registered."""
    fields = MeasuredLink.__required_keys__ | MeasuredLink.__optional_keys__
    if unknown := sorted(link.keys() - fields):
        raise TypeError(f"measured link: unexpected field(s) {', '.join(unknown)}")
    if missing := sorted(MeasuredLink.__required_keys__ - link.keys()):
        raise TypeError(f"measured link: missing field(s) {', '.join(missing)}")
    measured_by, delay_basis, loss_basis = link.get("measured_by"), link.get("delay_basis"), link.get("loss_basis")
    provenance = {
        "measured_by": _check_choice("measured_by", measured_by, MEASURERS),
        "delay_basis": _check_choice("delay_basis", delay_basis, DELAY_BASES),
        "loss_basis": _check_choice("loss_basis", loss_basis, LOSS_BASES),
    }
    numbers = {
        "loss_rate": link.get("loss_rate"),
        "delay_p50": link.get("delay_p50"),
        "delay_p99": link.get("delay_p99"),
        "delay_max": link.get("delay_max"),
        "interval_mean": link.get("interval_mean"),
    }
    if measured_by is not None:
        if delay_basis is None and any(numbers[d] is not None for d in ("delay_p50", "delay_p99", "delay_max")):
            raise DomainError("delay_basis", "is required with delays: what are they arrival minus?")
        if loss_basis is None and numbers["loss_rate"] is not None:
            raise DomainError("loss_basis", "is required with a loss rate: whose sequence numbers?")
    values = _link_values(link.get("T_s"), link.get("tau_dm"), link.get("theta_m"), link.get("b_o"), link.get("v_bo"))
    samples = link.get("samples")
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int) or samples < 0):
        raise DomainError("samples", f"must be an integer >= 0, got {samples!r}")
    measured: dict[str, Any] = {"samples": samples}
    for name, value in numbers.items():
        measured[name] = None if value is None else check_number(name, value)
    if measured["loss_rate"] is not None and measured["loss_rate"] > 1:
        raise DomainError("loss_rate", f"must be in [0, 1], got {numbers['loss_rate']!r}")
    return {
        "vehicle_id": link["vehicle_id"],
        "origin": "measured",
        "observed_at": now_utc(link["observed_at"], field="observed_at"),
        "source": _check_source(link["source"]),
        "created_at": now_utc(link.get("now")),
        **values,
        **measured,
        **provenance,
    }


def insert_measured_links(session: Session, rows: Sequence[dict[str, Any]]) -> int:
    """Append measured rows (from :func:`measured_link_values`) in one executemany ``INSERT``; returns the count.

    For a monitor's round of thousands of rows: :func:`record_measured_link` looks the vehicle up and flushes
    once per row (about 0.4 ms each on PostgreSQL, ``bench/bench_size.py --link-rows``).  The vehicles must
    exist (a foreign key refuses the statement, and with it every row, otherwise).
    """
    if rows:
        session.execute(insert(LinkStatistics), list(rows))
    return len(rows)


def current_declared_link(session: Session, *, vehicle_id: str) -> LinkStatistics | None:
    """The latest declared row of ``vehicle_id``, or ``None`` if it never declared one."""
    stmt = (
        select(LinkStatistics)
        .where(LinkStatistics.vehicle_id == vehicle_id, LinkStatistics.origin == "declared")
        .order_by(LinkStatistics.id.desc())
        .limit(1)
    )
    return session.scalars(stmt).first()


def get_link(session: Session, *, link_id: int) -> LinkStatistics:
    """One link-statistics row, or :class:`NotFoundError`."""
    row = session.get(LinkStatistics, link_id)
    if row is None:
        raise NotFoundError("link statistics", link_id)
    return row


def list_links(
    session: Session,
    *,
    vehicle_id: str,
    origin: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> tuple[list[LinkStatistics], int]:
    """A page of ``vehicle_id``'s link history, newest first, and the total; :class:`NotFoundError` if unknown."""
    get_vehicle(session, vehicle_id=vehicle_id, include_deleted=True)
    stmt = select(LinkStatistics).where(LinkStatistics.vehicle_id == vehicle_id)
    if origin is not None:
        if origin not in LINK_ORIGINS:
            raise DomainError("origin", f"must be one of {', '.join(LINK_ORIGINS)}, got {origin!r}")
        stmt = stmt.where(LinkStatistics.origin == origin)
    return paginate(session, stmt.order_by(LinkStatistics.id.desc()), offset=offset, limit=limit)
