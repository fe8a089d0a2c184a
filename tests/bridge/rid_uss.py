"""A USS's F3411-22a ``GET /uss/flights`` on 127.0.0.1, for the RID bridge's end-to-end test (own process).

``python -m tests.bridge.rid_uss TOKEN`` prints its port, then serves InterUSS's Zurich flight record
(``tests/bridge/data/interuss/zurich.json``) as F3411 ``GetFlightsResponse`` documents. Deterministic,
not timed: the k-th good response holds, of each flight, its state ``k // 2`` (so every state is served
twice, and the second time is a repeat the bridge must not publish again), plus one flight whose state is
invalid (track 365). The 3rd request answers HTTP 500 and the 5th a body that is not JSON; neither
advances the flights. A request without ``view`` gets 400, one without the bearer token 401.
"""

from __future__ import annotations

import json
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

RECORD = Path(__file__).parent / "data" / "interuss" / "zurich.json"


def _f3411(state: dict[str, object]) -> dict[str, object]:
    out = dict(state)
    out["timestamp"] = {"value": str(state["timestamp"]).replace("+00:00", "Z"), "format": "RFC3339"}
    return out


def main(token: str) -> None:
    flights = json.loads(RECORD.read_text())["flights"]
    lock = threading.Lock()
    count = {"requests": 0, "good": 0}

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: object) -> None:
            return

        def _send(self, status: int, body: bytes, ctype: str = "application/json") -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:
            url = urlparse(self.path)
            if url.path != "/uss/flights":
                return self._send(404, b'{"message": "not found"}')
            if self.headers.get("Authorization") != f"Bearer {token}":
                return self._send(401, b'{"message": "missing token"}')
            if "view" not in parse_qs(url.query):
                return self._send(400, b'{"message": "missing view"}')
            with lock:
                count["requests"] += 1
                n = count["requests"]
                if n == 3:
                    return self._send(500, b'{"message": "internal"}')
                if n == 5:
                    return self._send(200, b"<html>maintenance</html>", "text/html")
                k = count["good"] // 2
                count["good"] += 1
            out = []
            for f in flights:
                states = f["states"]
                out.append(
                    {
                        "id": f["flight_details"]["id"],
                        "aircraft_type": f.get("aircraft_type", "NotDeclared"),
                        "current_state": _f3411(states[min(k, len(states) - 1)]),
                    }
                )
            bad = _f3411(flights[0]["states"][0]) | {"track": 365}
            out.append({"id": "broken-uas", "aircraft_type": "Helicopter", "current_state": bad})
            ts = out[0]["current_state"]["timestamp"]  # type: ignore[index]
            self._send(200, json.dumps({"timestamp": ts, "flights": out}).encode())

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    print(server.server_address[1], flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main(sys.argv[1])
