"""Certificates anyone can verify: the deployment's signing keys, certificate JWS, JWKS, revocation lists.

- :mod:`utm.signing.keyring`: ES256 keys on disk (current, previous, retired), the JWK Set;
- :mod:`utm.signing.jws`: compact JWS signing, and a signer that follows rotations;
- :mod:`utm.signing.claims`: what a certificate and a revocation list claim;
- :mod:`utm.signing.verify`: the offline check ``utm certificates verify`` runs.

Nothing here touches the registry or the network; docs/certificates.md has the format.
"""

from utm.signing.claims import certificate_claims, revocation_claims
from utm.signing.errors import KeyringError
from utm.signing.jws import TYP_CERTIFICATE, TYP_REVOCATIONS, KeyringSigner, Signer
from utm.signing.keyring import ALGORITHM, KeyRecord, Keyring
from utm.signing.verify import RevocationList, Verdict, read_revocation_list, verify_certificate

__all__ = [
    "ALGORITHM",
    "TYP_CERTIFICATE",
    "TYP_REVOCATIONS",
    "KeyRecord",
    "Keyring",
    "KeyringError",
    "KeyringSigner",
    "RevocationList",
    "Signer",
    "Verdict",
    "certificate_claims",
    "read_revocation_list",
    "revocation_claims",
    "verify_certificate",
]
