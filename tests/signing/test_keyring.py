"""The key directory: init, rotate, retire, file modes, the JWK Set, and a signer that follows rotations."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import jwt
import pytest
from cryptography.hazmat.primitives.asymmetric import ec

from utm.signing import keyring
from utm.signing.errors import KeyringError
from utm.signing.jws import TYP_CERTIFICATE, KeyringSigner
from utm.signing.keyring import KEYRING_FILE, thumbprint


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_init_makes_a_private_directory_with_one_current_key(tmp_path: Path) -> None:
    d = tmp_path / "keys"
    ring = keyring.init(d)
    assert _mode(d) == 0o700
    assert _mode(d / KEYRING_FILE) == 0o600
    (pem,) = d.glob("*.key.pem")
    assert _mode(pem) == 0o600
    assert ring.current.state == "current" and ring.current.alg == "ES256"
    assert pem.name == f"{ring.current.kid}.key.pem"
    # the kid is the RFC 7638 thumbprint: anyone can recompute it from the published key
    (jwk,) = ring.jwks()["keys"]
    pub = jwt.PyJWK(jwk).key
    assert isinstance(pub, ec.EllipticCurvePublicKey) and thumbprint(pub) == jwk["kid"] == ring.current.kid
    assert set(jwk) == {"kty", "crv", "x", "y", "kid", "alg", "use"}  # no private member ("d")
    with pytest.raises(KeyringError, match="already holds a keyring"):
        keyring.init(d)


def test_rotate_keeps_the_old_key_published_and_retire_removes_it(tmp_path: Path) -> None:
    d = tmp_path / "keys"
    first = keyring.init(d).current.kid
    ring = keyring.rotate(d)
    second = ring.current.kid
    assert second != first
    assert [k["kid"] for k in ring.jwks()["keys"]] == [second, first]  # current first
    assert {r.kid: r.state for r in ring.records} == {first: "previous", second: "current"}
    with pytest.raises(KeyringError, match="only a previous key"):
        keyring.retire(d, second)
    ring = keyring.retire(d, first)
    assert [k["kid"] for k in ring.jwks()["keys"]] == [second]
    assert ring.retired_kids() == [first]
    assert not (d / f"{first}.key.pem").exists()  # its private key is gone
    with pytest.raises(KeyringError, match="no key"):
        keyring.retire(d, "nope")


def test_a_missing_or_tampered_keyring_is_refused_with_a_reason(tmp_path: Path) -> None:
    with pytest.raises(KeyringError, match="utm signing init"):
        keyring.load(tmp_path / "none")
    d = tmp_path / "keys"
    ring = keyring.init(d)
    other = keyring.init(tmp_path / "other")
    # another key's file under this kid's name: the thumbprint no longer matches
    (d / f"{ring.current.kid}.key.pem").write_bytes((tmp_path / "other" / f"{other.current.kid}.key.pem").read_bytes())
    with pytest.raises(KeyringError, match="thumbprint mismatch"):
        keyring.load(d)
    (d / KEYRING_FILE).write_text(json.dumps({"format": 99}))
    with pytest.raises(KeyringError, match="not a utm keyring"):
        keyring.load(d)


def test_the_signer_follows_a_rotation_made_by_another_writer(tmp_path: Path) -> None:
    d = tmp_path / "keys"
    keyring.init(d)
    signer = KeyringSigner(d, issuer="urn:utm:test", recheck_s=0.0)
    before = signer.signer()
    token = before.sign({"a": 1})
    header = jwt.get_unverified_header(token)
    assert header == {"alg": "ES256", "kid": before.kid, "typ": TYP_CERTIFICATE}
    key = jwt.PyJWK(signer.keyring().jwks()["keys"][0]).key
    assert jwt.api_jws.PyJWS().decode(token, key=key, algorithms=["ES256"]) == b'{"a":1}'
    keyring.rotate(d)
    after = signer.signer()
    assert after.kid != before.kid and after.kid == keyring.load(d).current.kid
    # a broken keyring file afterwards does not stop signing: the last good key stays
    (d / KEYRING_FILE).write_text("not json")
    assert signer.signer().kid == after.kid
