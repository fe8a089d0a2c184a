"""``utm certificates verify`` on a format 2 document (a certificate of a batch), as a subprocess."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from sqlalchemy import select

from tests.api.served import UTM
from tests.registry.data import DAY, HOUR, T0
from tests.signing.helpers import keys, registry
from utm.registry.batches import certificate_document
from utm.registry.certification import certify_fleet_bulk
from utm.registry.db import unit_of_work
from utm.registry.models import Certificate


def _verify(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([UTM, "certificates", "verify", *args], capture_output=True, text=True, timeout=60)


def test_the_cli_verifies_a_batch_certificate_offline_and_names_a_broken_inclusion(tmp_path: Path) -> None:
    factory = registry(tmp_path)
    signer = keys(tmp_path)
    with unit_of_work(factory) as s:
        certify_fleet_bulk(
            s,
            vehicle_ids=["a", "b", "balloon"],
            issued_by="k",
            validity=DAY,
            now=T0,
            signer=signer.signer(),
            batch=True,
        )
        cert = s.scalars(select(Certificate).where(Certificate.obstacle_id == "balloon").limit(1)).one()
        doc = certificate_document(s, cert)
    jwks = tmp_path / "jwks.json"
    jwks.write_text(json.dumps(signer.keyring().jwks()))
    good, bad = tmp_path / "cert.json", tmp_path / "bad.json"
    good.write_text(json.dumps(doc))
    bad.write_text(json.dumps({**doc, "r_s": doc["r_s"] * 0.5}))
    at = (T0 + HOUR).isoformat()
    ok = _verify(str(good), "--jwks", str(jwks), "--at", at)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "inclusion" in ok.stdout and ok.stdout.rstrip().endswith("VALID")
    no = _verify(str(bad), "--jwks", str(jwks), "--at", at, "--json")
    assert no.returncode == 1, no.stdout + no.stderr
    verdict = json.loads(no.stdout)
    assert verdict["valid"] is False and "not in the signed batch" in verdict["reason"]
