"""A Zenoh subscriber in its own process that validates every payload against ``schemas/`` (the files).

``python -m tests.bridge.zenoh_listener ENDPOINT KEY_EXPR SCHEMA EXPECTED TIMEOUT_S`` listens on
``ENDPOINT`` (so the publisher connects to it), prints ``ready``, then subscribes to ``KEY_EXPR`` and
validates each payload with ``jsonschema`` against ``schemas/SCHEMA``. It ends after ``EXPECTED``
valid payloads or ``TIMEOUT_S`` and prints one JSON line: ``{"valid": [...docs], "invalid": [...errors],
"keys": [...]}``.
"""

from __future__ import annotations

import json
import queue
import sys
import time
from pathlib import Path

import jsonschema
import zenoh

SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


def main(endpoint: str, key_expr: str, schema: str, expected: int, timeout_s: float) -> None:
    validator = jsonschema.Draft202012Validator(json.loads((SCHEMAS / schema).read_text(encoding="utf-8")))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    got: queue.Queue[tuple[str, bytes]] = queue.Queue()
    valid: list[object] = []
    invalid: list[str] = []
    keys: list[str] = []
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(key_expr, lambda s: got.put((str(s.key_expr), s.payload.to_bytes())))
        print("ready", flush=True)
        deadline = time.monotonic() + timeout_s
        while len(valid) < expected and time.monotonic() < deadline:
            try:
                key, payload = got.get(timeout=0.1)
            except queue.Empty:
                continue
            keys.append(key)
            try:
                doc = json.loads(payload)
                validator.validate(doc)
            except (ValueError, jsonschema.ValidationError) as exc:
                invalid.append(f"{key}: {str(exc)[:300]}")
                continue
            valid.append(doc)
        sub.undeclare()
    print(json.dumps({"valid": valid, "invalid": invalid, "keys": keys}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5]))
