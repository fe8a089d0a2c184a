"""Vehicles repository: create, read, list, update (version, supersede), soft delete."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import DAY, HOUR, T0, seed_balloon, seed_operator, seed_uav
from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry import certificates, vehicles
from utm.registry.certification import certify_pair
from utm.registry.db import unit_of_work
from utm.registry.models import Vehicle


def _count(s: Session) -> int:
    return int(s.scalar(select(func.count()).select_from(Vehicle)) or 0)


def test_create_and_get(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "uav-1", link=False)
    with factory() as s:
        v = vehicles.get_vehicle(s, vehicle_id="uav-1")
        assert (v.kind, v.operator_id, v.version, v.l, v.r_o) == ("uav", "op1", 1, 5.0, None)
        assert v.created_at == v.updated_at == T0


def test_partial_parameters_are_allowed_until_certification(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        vehicles.create_vehicle(s, id="u", operator_id="op1", kind="uav", r_m=1.0)
    with factory() as s:
        assert vehicles.get_vehicle(s, vehicle_id="u").l is None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "uav", "l": 0.0}, "l"),
        ({"kind": "uav", "b": -1.0}, "b"),
        ({"kind": "uav", "v_m": float("nan")}, "v_m"),
        ({"kind": "uav", "r_o": 1.0}, "r_o"),
        ({"kind": "obstacle", "l": 1.0}, "l"),
        ({"kind": "balloon"}, "kind"),
        ({"kind": "uav", "id": "bad id!"}, "id"),
    ],
)
def test_bad_input_names_the_field_and_writes_nothing(
    factory: sessionmaker[Session], kwargs: dict[str, object], field: str
) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
    args: dict[str, object] = {"id": "v1", "operator_id": "op1", **kwargs}
    with pytest.raises(DomainError) as err, unit_of_work(factory) as s:
        vehicles.create_vehicle(s, **args)  # type: ignore[arg-type]
    assert err.value.field == field
    with factory() as s:
        assert _count(s) == 0


def test_unknown_operator_and_duplicate_id(factory: sessionmaker[Session]) -> None:
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        vehicles.create_vehicle(s, id="v1", operator_id="nobody", kind="uav")
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "v1", link=False)
    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        seed_uav(s, "v2", link=False)
        seed_uav(s, "v1", link=False)
    with factory() as s:
        assert _count(s) == 1  # v2 rolled back with the failed block


def test_list_paginates_and_filters(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s, "op1")
        seed_operator(s, "op2")
        for k in range(5):
            seed_uav(s, f"u{k}", link=False)
        seed_balloon(s, "b0", op="op2", link=False)
    with factory() as s:
        rows, total = vehicles.list_vehicles(s, offset=1, limit=2)
        assert total == 6
        assert [v.id for v in rows] == ["u0", "u1"]
        rows, total = vehicles.list_vehicles(s, operator_id="op2")
        assert (total, [v.id for v in rows]) == (1, ["b0"])
        assert vehicles.list_vehicles(s, kind="uav")[1] == 5
        with pytest.raises(DomainError):
            vehicles.list_vehicles(s, limit=0)


def test_update_bumps_version_and_supersedes_both_directions(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        seed_uav(s, "c")
        ab = certify_pair(s, ownship_id="a", obstacle_id="b", issued_by="k", validity=DAY, now=T0)
        ba = certify_pair(s, ownship_id="b", obstacle_id="a", issued_by="k", validity=DAY, now=T0)
        bc = certify_pair(s, ownship_id="b", obstacle_id="c", issued_by="k", validity=DAY, now=T0)
    with unit_of_work(factory) as s:
        v = vehicles.update_vehicle(s, vehicle_id="a", changes={"b": 4.0}, now=T0 + HOUR)
        assert (v.version, v.b, v.updated_at) == (2, 4.0, T0 + HOUR)
    with factory() as s:
        for cert_id in (ab.id, ba.id):
            old = certificates.get_certificate(s, certificate_id=cert_id)
            assert (old.status, old.superseded_at) == ("superseded", T0 + HOUR)
            assert "version 2" in (old.superseded_reason or "")
        # the old rows keep the inputs they were issued from
        old_ab = certificates.get_certificate(s, certificate_id=ab.id)
        assert (old_ab.inputs["b"], old_ab.inputs["ownship_version"]) == (3.0, 1)
        assert certificates.get_certificate(s, certificate_id=ba.id).inputs["obstacle_version"] == 1
        assert certificates.get_certificate(s, certificate_id=bc.id).status == "valid"


def test_noop_update_writes_nothing(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        cert = certify_pair(s, ownship_id="a", obstacle_id="b", issued_by="k", validity=DAY, now=T0)
    with unit_of_work(factory) as s:
        assert vehicles.update_vehicle(s, vehicle_id="a", changes={"b": 3.0}, now=T0 + HOUR).version == 1
    with factory() as s:
        assert certificates.get_certificate(s, certificate_id=cert.id).status == "valid"


def test_update_refuses_bad_values_stale_versions_and_other_kinds_fields(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        cert = certify_pair(s, ownship_id="a", obstacle_id="b", issued_by="k", validity=DAY, now=T0)
    for changes, version, error in [
        ({"l": -1.0}, None, DomainError),
        ({"v_o": 1.0}, None, DomainError),
        ({"b": 9.0}, 7, ConflictError),
    ]:
        with pytest.raises(error), unit_of_work(factory) as s:
            vehicles.update_vehicle(s, vehicle_id="a", changes=changes, expected_version=version)
    with factory() as s:
        v = vehicles.get_vehicle(s, vehicle_id="a")
        assert (v.version, v.l, v.b) == (1, 5.0, 3.0)
        assert certificates.get_certificate(s, certificate_id=cert.id).status == "valid"


def test_concurrent_updates_conflict_instead_of_overwriting(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a", link=False)
    with pytest.raises(ConflictError), unit_of_work(factory) as mine:
        loaded = vehicles.get_vehicle(mine, vehicle_id="a")  # held: the session keeps version 1
        assert loaded.version == 1
        with unit_of_work(factory) as theirs:
            vehicles.update_vehicle(theirs, vehicle_id="a", changes={"b": 1.0})
        # PostgreSQL: UPDATE ... WHERE version = 1 matches nothing (stale);
        # SQLite (WAL): this read snapshot may not write after their commit (busy).
        vehicles.update_vehicle(mine, vehicle_id="a", changes={"b": 2.0})
    with factory() as s:
        v = vehicles.get_vehicle(s, vehicle_id="a")
        assert (v.version, v.b) == (2, 1.0)


def test_soft_delete_keeps_history_and_never_reuses_the_id(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        cert = certify_pair(s, ownship_id="a", obstacle_id="b", issued_by="k", validity=DAY, now=T0)
    with unit_of_work(factory) as s:
        vehicles.delete_vehicle(s, vehicle_id="b", now=T0 + HOUR)
    with factory() as s:
        with pytest.raises(NotFoundError):
            vehicles.get_vehicle(s, vehicle_id="b")
        assert vehicles.get_vehicle(s, vehicle_id="b", include_deleted=True).deleted_at == T0 + HOUR
        assert vehicles.list_vehicles(s)[1] == 1
        old = certificates.get_certificate(s, certificate_id=cert.id)
        assert (old.status, old.superseded_at) == ("superseded", T0 + HOUR)
    with pytest.raises(ConflictError, match="not reused"), unit_of_work(factory) as s:
        seed_uav(s, "b", link=False)
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        vehicles.delete_vehicle(s, vehicle_id="b")
