"""Signed certificates for verifier tests: issued by the real registry on a SQLite file."""

from __future__ import annotations

import base64
import datetime as dt
import json
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import DAY, T0, seed_balloon, seed_operator, seed_uav
from utm.registry.certification import certify_many
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.radius_policy import DEFAULT_CHOICE, FORMULA_1_CHOICE, FormulaChoice
from utm.signing import keyring
from utm.signing.jws import KeyringSigner, Signer

ISSUER = "urn:utm:test"


def registry(tmp_path: Path) -> sessionmaker[Session]:
    engine = create_engine_for(f"sqlite:///{tmp_path / 'utm.sqlite3'}")
    upgrade_to_head(engine)
    factory = session_factory(engine)
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b", l=4.0, v_m=12.0)
        seed_balloon(s, "balloon")
    return factory


def keys(tmp_path: Path) -> KeyringSigner:
    directory = tmp_path / "signing"
    keyring.init(directory, now=T0 - DAY)
    return KeyringSigner(directory, issuer=ISSUER, recheck_s=0.0)


def issue(
    factory: sessionmaker[Session],
    signer: Signer,
    pairs: list[tuple[str, str]],
    *,
    formula: FormulaChoice = DEFAULT_CHOICE,
    now: dt.datetime = T0,
    validity: dt.timedelta = DAY,
) -> list[str]:
    """The JWS of each pair's new certificate."""
    with unit_of_work(factory) as s:
        rows = certify_many(
            s, pairs=pairs, issued_by="key_test", validity=validity, now=now, formula=formula, signer=signer
        )
        out = [r.jws for r in rows]
    assert all(isinstance(t, str) for t in out)
    return [t for t in out if t is not None]


def claims_of(token: str) -> dict[str, Any]:
    payload = token.split(".")[1]
    return json.loads(base64.urlsafe_b64decode(payload + "=" * (-len(payload) % 4)))  # type: ignore[no-any-return]


FORMULA_1 = FORMULA_1_CHOICE
