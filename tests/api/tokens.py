"""A test authorization server: RSA and EC signing keys, their JWKS (file or loopback URL), and tokens."""

from __future__ import annotations

import contextlib
import http.server
import json
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jwt
from cryptography.hazmat.primitives.asymmetric import ec, rsa
from jwt.algorithms import ECAlgorithm, RSAAlgorithm

ISS = "https://auth.utm-test.example/"
AUD = "utm-test-service"


def _public_jwk(private: Any, kid: str, alg: str) -> dict[str, Any]:
    to_jwk = RSAAlgorithm.to_jwk if alg == "RS256" else ECAlgorithm.to_jwk
    jwk: dict[str, Any] = to_jwk(private.public_key(), as_dict=True)
    return jwk | {"kid": kid, "alg": alg, "use": "sig"}


@dataclass
class Issuer:
    """Signing keys by kid (``rsa-1``: RS256, ``ec-1``: ES256) and the tokens they sign."""

    keys: dict[str, tuple[Any, str]] = field(default_factory=dict)

    @classmethod
    def new(cls) -> Issuer:
        return cls(
            {
                "rsa-1": (rsa.generate_private_key(public_exponent=65537, key_size=2048), "RS256"),
                "ec-1": (ec.generate_private_key(ec.SECP256R1()), "ES256"),
            }
        )

    def jwks(self) -> dict[str, Any]:
        return {"keys": [_public_jwk(k, kid, alg) for kid, (k, alg) in self.keys.items()]}

    def write(self, path: Path) -> Path:
        """Write the JWKS atomically (as a key rotation would)."""
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.jwks()))
        tmp.replace(path)
        return path

    def token(
        self,
        scope: str | None = "utm.auditor",
        *,
        kid: str = "rsa-1",
        sub: str = "alice",
        lifetime: float = 600.0,
        headers: dict[str, Any] | None = None,
        signer: Any = None,
        **claims: Any,
    ) -> str:
        """A token signed by ``kid``'s key (or ``signer``); ``claims`` add to or (as ``None``) remove defaults."""
        private, alg = self.keys[kid]
        now = int(time.time())
        body: dict[str, Any] = {"iss": ISS, "aud": AUD, "sub": sub, "iat": now, "exp": now + lifetime}
        if scope is not None:
            body["scope"] = scope
        body |= claims
        body = {k: v for k, v in body.items() if v is not None}
        return jwt.encode(body, signer or private, algorithm=alg, headers={"kid": kid} | (headers or {}))


def unsigned(claims: dict[str, Any], kid: str = "rsa-1") -> str:
    """An ``alg: none`` token (PyJWT writes one only when asked for algorithm None)."""
    return jwt.encode(claims, None, algorithm="none", headers={"kid": kid})


@contextlib.contextmanager
def serve_jwks(issuer: Issuer, status: int = 200) -> Iterator[tuple[str, list[int]]]:
    """The JWKS over HTTP on a free loopback port (or ``status`` errors); yields its URL and a fetch counter."""
    fetches: list[int] = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            fetches.append(1)
            body = json.dumps(issuer.jwks() if status == 200 else {"error": "down"}).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: Any) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/.well-known/jwks.json", fetches
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
