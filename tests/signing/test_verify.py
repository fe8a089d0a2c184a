"""Offline verification: a good certificate passes; every way of being wrong fails with its own reason."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import DAY, HOUR, T0
from tests.signing.helpers import FORMULA_1, ISSUER, claims_of, issue, keys, registry
from utm.registry.certificates import revoke_certificate
from utm.registry.db import unit_of_work
from utm.registry.pair_records import canonical_json
from utm.registry.radius_policy import FormulaChoice
from utm.signing import keyring, read_revocation_list, verify_certificate
from utm.signing.claims import revocation_claims
from utm.signing.jws import TYP_REVOCATIONS, KeyringSigner, Signer, b64url
from utm.signing.verify import _canonical_hash

AT = T0 + HOUR


@pytest.fixture
def setup(tmp_path: Path) -> tuple[sessionmaker[Session], KeyringSigner]:
    return registry(tmp_path), keys(tmp_path)


def _reasons(token: str, signer: KeyringSigner, **kw: object) -> str | None:
    v = verify_certificate(token, signer.keyring().jwks(), at=kw.pop("at", AT), **kw)  # type: ignore[arg-type]
    return v.reason


def test_formula_1_and_2_certificates_verify_and_state_their_claims(setup: tuple) -> None:
    factory, signer = setup
    (f2, f2b) = issue(factory, signer.signer(), [("a", "balloon"), ("a", "b")])
    (f1,) = issue(factory, signer.signer(), [("b", "a")], formula=FORMULA_1)
    jwks = signer.keyring().jwks()
    for token in (f2, f2b, f1):
        v = verify_certificate(token, jwks, at=AT)
        assert v.valid, v.checks
        assert [c.name for c in v.checks] == ["signature", "formula", "validity", "revocation"]
    c = claims_of(f2)
    assert (c["iss"], c["ownship_id"], c["obstacle_id"]) == (ISSUER, "a", "balloon")
    assert c["formula"]["name"] == "utm/held-age-bound" and c["held_age"]["n_max"] == c["inputs"]["n_max"]
    assert (c["iat"], c["nbf"], c["exp"]) == (int(T0.timestamp()),) * 2 + (int((T0 + DAY).timestamp()),)
    assert claims_of(f1)["held_age"] is None
    assert claims_of(f2b)["inputs"]["obstacle_kind"] == "uav"  # v_o recomputed from the obstacle UAV's l, v_m


def test_the_verifier_hashes_inputs_exactly_as_the_registry_does() -> None:
    doc = {"b": 0.1, "a": None, "n": 3, "x": 1e-300}
    import hashlib

    assert _canonical_hash(doc) == hashlib.sha256(canonical_json(doc).encode()).hexdigest()


def _resign(signer: Signer, token: str, rehash: bool = False, **changes: object) -> str:
    claims = claims_of(token)
    for path, value in changes.items():
        doc = claims
        *parents, last = path.split("__")
        for p in parents:
            doc = doc[p]
        doc[last] = value
    if rehash:
        claims["inputs_hash"] = _canonical_hash(claims["inputs"])
    return signer.sign(claims)


def test_tampered_payload_fails_the_signature(setup: tuple) -> None:
    factory, signer = setup
    (token,) = issue(factory, signer.signer(), [("a", "balloon")])
    h, _, s = token.split(".")
    claims = claims_of(token)
    claims["r_s"] = claims["r_s"] - 5.0  # a smaller radius, keeping the old signature
    forged = f"{h}.{b64url(json.dumps(claims).encode())}.{s}"
    assert "signature does not verify" in (_reasons(forged, signer) or "")


def test_wrong_key_and_unknown_kid_fail(setup: tuple, tmp_path: Path) -> None:
    factory, signer = setup
    (token,) = issue(factory, signer.signer(), [("a", "balloon")])
    other = keyring.init(tmp_path / "other")
    # signed by another key that claims this deployment's kid
    impostor = Signer(signer.signer().kid, ISSUER, other.current_private_key())
    assert "signature does not verify" in (_reasons(impostor.sign(claims_of(token)), signer) or "")
    # signed by a key the JWK Set does not hold
    stranger = Signer(other.current.kid, ISSUER, other.current_private_key())
    assert "not in the JWK Set" in (_reasons(stranger.sign(claims_of(token)), signer) or "")


def test_validity_window(setup: tuple) -> None:
    factory, signer = setup
    (token,) = issue(factory, signer.signer(), [("a", "balloon")], validity=HOUR)
    assert "expired at" in (_reasons(token, signer, at=T0 + HOUR) or "")
    assert "not yet valid" in (_reasons(token, signer, at=T0 - dt.timedelta(seconds=1)) or "")
    assert _reasons(token, signer, at=T0) is None
    assert _reasons(token, signer, at=T0 + HOUR - dt.timedelta(seconds=1)) is None


def test_a_signed_certificate_still_cannot_claim_a_number_its_inputs_do_not_give(setup: tuple) -> None:
    factory, signer = setup
    s = signer.signer()
    (f2,) = issue(factory, s, [("a", "balloon")])
    (f1,) = issue(factory, s, [("b", "balloon")], formula=FORMULA_1)
    c = claims_of(f2)
    cases = {
        "r_s": _resign(s, f2, r_s=c["r_s"] - 1e-9),
        "r_s_plus_r_o": _resign(s, f2, r_s_plus_r_o=c["r_s_plus_r_o"] + 1.0),
        "age_bound": _resign(s, f2, held_age__age_bound=c["held_age"]["age_bound"] - 0.5),
        "n_max (from risk_per_hour)": _resign(
            s, f2, True, held_age__n_max=c["held_age"]["n_max"] - 1, inputs__n_max=c["held_age"]["n_max"] - 1
        ),
        "inputs_hash": _resign(s, f2, inputs__tau_dm=0.1),  # a smaller delay, hash left alone
        "condition_iii.holds": _resign(s, f1, condition_iii__holds=not claims_of(f1)["condition_iii"]["holds"]),
    }
    for what, token in cases.items():
        reason = _reasons(token, signer) or ""
        assert what in reason, (what, reason)
    # inputs changed consistently with their hash, radius left: the recomputation catches it
    assert "age_bound = " in (_reasons(_resign(s, f2, True, inputs__tau_dm=0.1), signer) or "")
    assert "r_e = " in (_reasons(_resign(s, f1, True, inputs__tau_dm=0.1), signer) or "")


def test_unknown_formula_or_version_fails(setup: tuple) -> None:
    factory, signer = setup
    s = signer.signer()
    (token,) = issue(factory, s, [("a", "balloon")])
    assert "version '9.9.9' is unknown" in (_reasons(_resign(s, token, formula__version="9.9.9"), signer) or "")
    assert "unknown formula 'x/y'" in (_reasons(_resign(s, token, formula__name="x/y"), signer) or "")
    assert "claims format" in (_reasons(_resign(s, token, format=2), signer) or "")


def test_revoked_certificates_fail_from_their_revocation_time(setup: tuple) -> None:
    factory, signer = setup
    s = signer.signer()
    token, other = issue(factory, s, [("a", "balloon"), ("b", "balloon")])
    cid = claims_of(token)["jti"]
    revoked_at = T0 + dt.timedelta(minutes=30)
    with unit_of_work(factory) as sess:
        revoke_certificate(sess, certificate_id=cid, reason="test", revoked_by="k", now=revoked_at)
    from utm.registry.signatures import revoked_unexpired

    with factory() as sess:
        revoked = revoked_unexpired(sess, now=T0 + HOUR)
        assert revoked_unexpired(sess, now=T0 + 2 * DAY) == []  # expired certificates leave the list
    listing = s.sign(
        revocation_claims(issuer=ISSUER, now=T0 + HOUR, ttl=HOUR, revoked=revoked, retired_kids=[]), typ=TYP_REVOCATIONS
    )
    jwks = signer.keyring().jwks()
    rl = read_revocation_list(listing, jwks)
    v = verify_certificate(token, jwks, at=AT, revocations=rl)
    assert not v.valid and v.reason == f"revoked at {revoked_at.isoformat()}"
    assert verify_certificate(token, jwks, at=T0 + dt.timedelta(minutes=10), revocations=rl).valid  # before revocation
    assert verify_certificate(other, jwks, at=AT, revocations=rl).valid
    # a stale list proves nothing
    stale = verify_certificate(other, jwks, at=T0 + 2 * HOUR, revocations=rl)
    assert not stale.valid and "revocation list expired" in (stale.reason or "")
    # a certificate JWS is not a revocation list, and a list is not a certificate
    with pytest.raises(ValueError, match="typ"):
        read_revocation_list(token, jwks)
    assert "typ" in (_reasons(listing, signer) or "")


def test_rotation_old_certificates_verify_while_published_and_fail_clearly_once_retired(setup: tuple) -> None:
    factory, signer = setup
    (old,) = issue(factory, signer.signer(), [("a", "balloon")])
    old_kid = signer.signer().kid
    keyring.rotate(signer.directory, now=T0 + dt.timedelta(minutes=1))
    (new,) = issue(factory, signer.signer(), [("b", "balloon")], now=T0 + dt.timedelta(minutes=2))
    assert claims_of(new)["jti"] != claims_of(old)["jti"] and signer.signer().kid != old_kid
    jwks = signer.keyring().jwks()
    assert verify_certificate(old, jwks, at=AT).valid and verify_certificate(new, jwks, at=AT).valid
    ring = keyring.retire(signer.directory, old_kid, now=T0 + dt.timedelta(minutes=3))
    jwks = ring.jwks()
    v = verify_certificate(old, jwks, at=AT)
    assert not v.valid and "not in the JWK Set" in (v.reason or "")
    listing = signer.signer().sign(
        revocation_claims(issuer=ISSUER, now=T0 + HOUR, ttl=HOUR, revoked=[], retired_kids=ring.retired_kids()),
        typ=TYP_REVOCATIONS,
    )
    v = verify_certificate(old, jwks, at=AT, revocations=read_revocation_list(listing, jwks))
    retired = f"the certificate is signed by key {old_kid}, which is retired (no longer published)"
    assert not v.valid and v.reason == retired
    assert verify_certificate(new, jwks, at=AT).valid


def test_garbage_is_refused_not_raised(setup: tuple) -> None:
    _, signer = setup
    for token in ("", "abc", "a.b.c", "e30.e30.e30"):
        v = verify_certificate(token, signer.keyring().jwks(), at=AT)
        assert not v.valid and v.reason


@pytest.mark.parametrize("risk", [None, 1e-9])
def test_formula_2_with_a_given_n_max_or_another_risk_verifies(setup: tuple, risk: float | None) -> None:
    factory, signer = setup
    choice = FormulaChoice.of(n_max=3) if risk is None else FormulaChoice.of(risk_per_hour=risk)
    (token,) = issue(factory, signer.signer(), [("a", "balloon")], formula=choice)
    assert _reasons(token, signer) is None


def test_out_of_range_times_and_an_empty_jwk_set_are_reasons_not_crashes(setup: tuple) -> None:
    factory, signer = setup
    s = signer.signer()
    (token,) = issue(factory, s, [("a", "balloon")])
    assert "out of range" in (_reasons(_resign(s, token, exp=1e300), signer) or "")
    assert "NumericDate" in (_reasons(_resign(s, token, nbf="soon"), signer) or "")
    v = verify_certificate(token, {"nokeys": []}, at=AT)
    assert not v.valid and "not a JWK Set" in (v.reason or "")
