"""The deployment CA and the certificates it issues: what a TLS peer and the router's ACL read of them."""

from __future__ import annotations

import datetime as dt
import ipaddress
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from sqlalchemy.orm import Session, sessionmaker

from utm.bus.ca import create_ca, issue
from utm.bus.deployment import BusDir, init_bus, issue_credential, load_credential
from utm.errors import DomainError, NotFoundError
from utm.registry import bus_credentials
from utm.registry.db import unit_of_work


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_ca_is_an_ec_p256_ca_and_signs_what_it_issues() -> None:
    ca, _ = create_ca("t")
    leaf = issue(ca, "op.opA.1")
    cert = x509.load_pem_x509_certificate(leaf.cert_pem)
    assert isinstance(ca.key.public_key(), ec.EllipticCurvePublicKey)
    assert ca.key.curve.name == "secp256r1"
    assert ca.cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    cert.verify_directly_issued_by(ca.cert)  # raises if the signature or the issuer is wrong
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "op.opA.1"
    eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert list(eku) == [ExtendedKeyUsageOID.CLIENT_AUTH]
    assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca


def test_router_certificate_names_its_hosts(bus: BusDir) -> None:
    cert = _cert(bus.router / "cert.pem")
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1")]
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    eku = set(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
    assert ExtendedKeyUsageOID.SERVER_AUTH in eku


def test_a_router_credential_is_a_server_certificate_for_its_own_hosts(
    bus: BusDir, factory: sessionmaker[Session]
) -> None:
    with unit_of_work(factory) as s:
        cred = issue_credential(bus, s, role="router", hosts=["router-2.example", "10.0.0.2"])
    assert cred.role == "router" and cred.common_name.startswith("router.")
    assert cred.common_name != bus.router_common_name
    cert = _cert(cred.cert)
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["router-2.example"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.0.0.2")]
    eku = set(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
    assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= eku
    with factory() as s:
        row = bus_credentials.find_credential(s, cred.common_name)
        assert (row.role, row.operator_id) == ("router", None)


def test_private_keys_are_written_0600(bus: BusDir, factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        cred = issue_credential(bus, s, role="operator", operator_id="opA")
    for key in (bus.ca_key, bus.router / "key.pem", cred.key):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600, key


def test_issued_credential_is_recorded_with_a_unique_name_and_short_validity(
    bus: BusDir, factory: sessionmaker[Session]
) -> None:
    with unit_of_work(factory) as s:
        a = issue_credential(bus, s, role="operator", operator_id="opA")
        b = issue_credential(bus, s, role="operator", operator_id="opA", days=0.5)
    assert a.common_name != b.common_name
    assert a.common_name == f"op.opA.{a.serial}"
    assert _cert(a.cert).serial_number == int(a.serial, 16)
    with factory() as s:
        rows = {r.common_name: r for r in bus_credentials.list_credentials(s)}
    assert rows[a.common_name].not_after - rows[a.common_name].not_before <= dt.timedelta(days=7, minutes=5)
    assert rows[b.common_name].not_after == _cert(b.cert).not_valid_after_utc
    assert load_credential(a.path).operator_id == "opA"


def test_bad_requests_issue_nothing(bus: BusDir, factory: sessionmaker[Session], tmp_path: Path) -> None:
    cases: list[tuple[dict[str, object], type[Exception], str]] = [
        ({"role": "operator"}, DomainError, "operator"),
        ({"role": "service", "operator_id": "opA"}, DomainError, "operator"),
        ({"role": "pilot"}, DomainError, "role"),
        ({"role": "operator", "operator_id": "nobody"}, NotFoundError, ""),
        ({"role": "operator", "operator_id": "opA", "days": -1.0}, DomainError, "days"),
    ]
    for kwargs, error, field in cases:
        with pytest.raises(error) as info, unit_of_work(factory) as s:
            issue_credential(bus, s, out=tmp_path / "out", **kwargs)  # type: ignore[arg-type]
        if field:
            assert getattr(info.value, "field", None) == field
        assert not (tmp_path / "out" / "key.pem").exists()
    with factory() as s:
        assert [r.role for r in bus_credentials.list_credentials(s)] == []


def test_simulator_credentials_exist_only_in_a_simulation_deployment(
    tmp_path: Path, factory: sessionmaker[Session]
) -> None:
    prod = init_bus(tmp_path / "prod", hosts=["127.0.0.1"], simulation=False)
    with pytest.raises(DomainError, match="not a simulation deployment"), unit_of_work(factory) as s:
        issue_credential(prod, s, role="simulator", operator_id="opA")


def test_init_refuses_a_directory_that_holds_a_bus(bus: BusDir) -> None:
    with pytest.raises(DomainError, match="already holds a bus"):
        init_bus(bus.path, hosts=["127.0.0.1"])


def test_revoke_by_serial_or_name_once(bus: BusDir, factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        a = issue_credential(bus, s, role="auditor")
        b = issue_credential(bus, s, role="auditor")
    with unit_of_work(factory) as s:
        assert bus_credentials.revoke_credential(s, a.serial).common_name == a.common_name
        assert bus_credentials.revoke_credential(s, b.common_name).serial == b.serial
    from utm.errors import ConflictError

    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        bus_credentials.revoke_credential(s, a.common_name)
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        bus_credentials.revoke_credential(s, "op.nobody.0")
