"""Register a scenario's vehicles and declared links in the registry: through the library or the REST API.

What is registered is what the vehicles would declare (SI units):

- a ``uav``: ``r_m`` (its radius), ``l``, ``v_m``, ``b``, ``v_b``;
- an ``obstacle``: ``r_o`` (its radius) and ``v_o``, its declared bound or,
  if it has none, the largest ``||xi_o'||`` bound any UAV of the scenario
  derives for it (:meth:`sim_agents.radii.FleetArrays.v_o`);
- every vehicle's link as a broadcaster: ``T_s``, the declared ``tau_dm``
  and ``theta_m``, and ``b_o = b``, ``v_bo = v_b`` (its broadcast carries its
  navigation noise, :mod:`sim_agents.engine`).

Both back ends are idempotent: a vehicle that exists with the same
parameters and the same current declaration is left alone (no new version,
no superseded certificates), so a scenario can be run again and again.
The registry certifies each directed pair with its own ``v_o``; under a
scenario's ``"uniform"`` radius policy the simulated controllers keep the
largest radius of their pairs, so the monitor's thresholds are never above
what the controllers hold.

This module does I/O (database or HTTP); :func:`registry_records` is pure.
"""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np

from sim_agents.radii import FleetArrays
from sim_agents.spec import ScenarioSpec
from utm.errors import NotFoundError, UtmError

__all__ = [
    "LINK_FIELDS",
    "RegistrationError",
    "RegistrationReport",
    "RegistryRecord",
    "register_in_database",
    "register_through_api",
    "registry_records",
]

logger = logging.getLogger(__name__)

LINK_FIELDS = ("T_s", "tau_dm", "theta_m", "b_o", "v_bo")
SOURCE = "utm sim run"


class RegistrationError(UtmError):
    """The registry (or the API) refused the scenario's vehicles; the message says what it answered."""


@dataclass(frozen=True)
class RegistryRecord:
    """One vehicle as the registry stores it: kind, parameters and current link declaration (SI)."""

    vehicle_id: str
    kind: str
    params: dict[str, float]
    link: dict[str, float]


@dataclass
class RegistrationReport:
    """What a registration did."""

    created: list[str] = field(default_factory=list)
    updated: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    links_declared: list[str] = field(default_factory=list)
    certificates: int = 0


def registry_records(spec: ScenarioSpec) -> list[RegistryRecord]:
    """The registry rows of ``spec``'s vehicles (see the module docstring)."""
    fleet = FleetArrays.from_spec(spec)
    uavs = np.flatnonzero(fleet.is_uav)
    records = []
    for j, v in enumerate(spec.vehicles):
        if v.kind == "uav":
            params = {"r_m": v.radius, "l": v.l, "v_m": v.v_m, "b": v.noise.b, "v_b": v.noise.v_b}
        else:
            own = uavs[uavs != j]
            if own.size:
                v_o = float(fleet.v_o(own, np.full(own.size, j)).max())
            else:
                v_o = float(fleet.v_m[j] if fleet.controlled[j] else fleet.speed0[j])
            params = {"r_o": v.radius, "v_o": v_o if v.v_o is None else v.v_o}
        link = {
            "T_s": v.link.T_s,
            "tau_dm": v.link.declared_tau_dm,
            "theta_m": v.link.declared_theta_m,
            "b_o": v.noise.b,
            "v_bo": v.noise.v_b,
        }
        records.append(RegistryRecord(v.id, v.kind, {k: float(x) for k, x in params.items()}, link))
    return records


def _same(a: dict[str, Any], b: dict[str, float]) -> bool:
    return all(a.get(k) is not None and abs(float(a[k]) - b[k]) <= 1e-12 * max(1.0, abs(b[k])) for k in b)


def register_in_database(
    records: list[RegistryRecord],
    database_url: str,
    *,
    operator_id: str = "sim",
    certify: bool = False,
    validity: dt.timedelta = dt.timedelta(days=1),
    formula: str | None = None,
    risk_per_hour: float | None = None,
) -> RegistrationReport:
    """Register ``records`` in the registry at ``database_url`` (migrated to head first), in one transaction.

    ``formula`` / ``risk_per_hour`` choose how ``certify`` certifies (``None``: the registry's default,
    formula 2 at 1e-6 per flight hour); pass the scenario's, so certificates and controllers agree.
    """
    from utm.registry import certification, links, operators, vehicles
    from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
    from utm.registry.radius_policy import FormulaChoice

    report = RegistrationReport()
    engine = create_engine_for(database_url)
    try:
        upgrade_to_head(engine)
        with unit_of_work(session_factory(engine)) as session:
            try:
                operators.get_operator(session, operator_id=operator_id)
            except NotFoundError:
                operators.create_operator(session, id=operator_id, name=f"simulation ({operator_id})")
            for rec in records:
                try:
                    row = vehicles.get_vehicle(session, vehicle_id=rec.vehicle_id)
                except NotFoundError:
                    # mypy cannot see that the parameter names never include ``now``.
                    vehicles.create_vehicle(
                        session,
                        id=rec.vehicle_id,
                        operator_id=operator_id,
                        kind=rec.kind,
                        **rec.params,  # type: ignore[arg-type]
                    )
                    report.created.append(rec.vehicle_id)
                else:
                    if row.kind != rec.kind:
                        raise RegistrationError(
                            f"vehicle {rec.vehicle_id!r} is registered as {row.kind!r}, the scenario says {rec.kind!r}"
                        )
                    before = row.version
                    vehicles.update_vehicle(session, vehicle_id=rec.vehicle_id, changes=rec.params)
                    (report.updated if row.version != before else report.unchanged).append(rec.vehicle_id)
                current = links.current_declared_link(session, vehicle_id=rec.vehicle_id)
                if current is None or not _same({k: getattr(current, k) for k in LINK_FIELDS}, rec.link):
                    lk = rec.link
                    links.declare_link(
                        session,
                        vehicle_id=rec.vehicle_id,
                        source=SOURCE,
                        T_s=lk["T_s"],
                        tau_dm=lk["tau_dm"],
                        theta_m=lk["theta_m"],
                        b_o=lk["b_o"],
                        v_bo=lk["v_bo"],
                    )
                    report.links_declared.append(rec.vehicle_id)
            if certify:
                certs = certification.certify_fleet(
                    session,
                    vehicle_ids=[r.vehicle_id for r in records],
                    issued_by=SOURCE,
                    validity=validity,
                    formula=FormulaChoice.of(formula, risk_per_hour=risk_per_hour),
                )
                report.certificates = len(certs)
    finally:
        engine.dispose()
    logger.info(
        "registry: %d created, %d updated, %d unchanged, %d links declared, %d certificates",
        len(report.created),
        len(report.updated),
        len(report.unchanged),
        len(report.links_declared),
        report.certificates,
    )
    return report


def _check(response: httpx.Response, *ok: int) -> httpx.Response:
    if response.status_code not in ok:
        try:
            detail = response.json().get("detail") or response.text
        except ValueError:
            detail = response.text
        raise RegistrationError(
            f"{response.request.method} {response.request.url.path}: HTTP {response.status_code}: {detail}"
        )
    return response


def register_through_api(
    records: list[RegistryRecord],
    client: httpx.Client,
    *,
    operator_id: str | None = "sim",
    certify: bool = False,
    validity_s: float = 86400.0,
    formula: str | None = None,
    risk_per_hour: float | None = None,
) -> RegistrationReport:
    """Register ``records`` through the REST API with ``client`` (base URL and bearer key set on it).

    With an admin key the operator ``operator_id`` is created if missing; an
    operator key registers under its own operator (pass ``operator_id=None``
    or its id).  ``certify`` (authority or admin key) certifies every directed
    pair among the vehicles, by ``formula`` / ``risk_per_hour`` (``None``: the
    service's default).  Raises :class:`RegistrationError` with the API's
    problem detail on any refusal.
    """
    report = RegistrationReport()
    if operator_id is not None:
        r = client.post("/v1/operators", json={"id": operator_id, "name": f"simulation ({operator_id})"})
        if r.status_code == 403:
            logger.info("key may not create operators; registering under the key's own operator")
            operator_id = None
        else:
            _check(r, 201, 409)
    for rec in records:
        r = client.get(f"/v1/vehicles/{rec.vehicle_id}")
        if r.status_code == 404:
            body: dict[str, Any] = {"id": rec.vehicle_id, "kind": rec.kind, **rec.params}
            if operator_id is not None:
                body["operator_id"] = operator_id
            _check(client.post("/v1/vehicles", json=body), 201)
            report.created.append(rec.vehicle_id)
        else:
            stored = _check(r, 200).json()
            if stored["kind"] != rec.kind:
                raise RegistrationError(
                    f"vehicle {rec.vehicle_id!r} is registered as {stored['kind']!r}, the scenario says {rec.kind!r}"
                )
            if _same(stored, rec.params):
                report.unchanged.append(rec.vehicle_id)
            else:
                _check(client.patch(f"/v1/vehicles/{rec.vehicle_id}", json=rec.params), 200)
                report.updated.append(rec.vehicle_id)
        current = _check(client.get(f"/v1/vehicles/{rec.vehicle_id}/links/current"), 200).json().get("declared")
        if current is None or not _same(current, rec.link):
            _check(client.post(f"/v1/vehicles/{rec.vehicle_id}/links", json={**rec.link, "source": SOURCE}), 201)
            report.links_declared.append(rec.vehicle_id)
    if certify:
        order: dict[str, Any] = {"vehicle_ids": [rec.vehicle_id for rec in records], "validity_s": validity_s}
        if formula is not None:
            order["formula"] = formula
        if risk_per_hour is not None:
            order["risk_per_hour"] = risk_per_hour
        r = _check(client.post("/v1/certifications/fleet", json=order), 201)
        doc = r.json()
        report.certificates = int(doc["issued"])
    return report
