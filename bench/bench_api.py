"""Benchmark: the REST API under load, measured from a second process on loopback.

Targets (issue 2), one uvicorn worker:

- ``POST /v1/radius`` at >= 3,000 requests/s with p99 latency < 20 ms;
- persisted ``POST /v1/certifications`` at >= 1,000 requests/s;
- ``POST /v1/radius`` with the per-identity rate limiter on at >= 0.9x of it off (issue 13).

``utm serve`` runs in a subprocess on a fresh SQLite file; the load comes from
``wrk`` (a C load generator) in another process, with a Lua script that sets the
POST body and the ``Authorization`` header and writes the latency percentiles.
Baseline, in the same run and the same way: a bare ASGI app under the same
uvicorn that answers a fixed JSON body without routing, validation, auth or
math -- the ceiling of server plus loopback on this machine -- measured in every
round beside the service (medians).  Issue 15's target: ``/v1/radius`` at >= 30 %
of it per worker, per second of server CPU (``against_ceiling``); the route
without its fast path (``UTM_API_FAST_PATH=false``) is measured in the same rounds.
``--workers 1,2`` (with ``--database-url``) adds the scaling in workers, each count
beside the bare app with as many workers; ``--shared-stores redis,memcached`` adds, for each count and
store, ``/v1/radius`` with the rate limiter on that one shared store (Debian's server, started on a free
loopback port by ``tests/api/stores.py``), what several workers need to keep one limit.

The service runs with the rate limiter on (``UTM_RATE_LIMIT=1000000/second``: every request is counted,
none is refused, so the figure is the limiter's cost, not its refusals); a second ``utm serve`` on the
same registry runs with ``UTM_RATE_LIMIT=off``, and ``--rounds`` radius runs alternate between the two
(off, on, off, on, ...) so that the machine's load drifts into both alike.  The ratio is of the medians.

    apt-get install -y wrk        # Debian's wrk 4.x, if `wrk` is missing
    .venv/bin/python bench/bench_api.py [--duration 5] [--connections 16] [--rounds 3] [--database-url URL]
        [--workers 1,2 [--shared-stores redis,memcached]]

Writes bench/results/api.json (api_postgresql.json with --database-url) and prints it.  wrk measures latency per
request on open connections (closed loop), so p99 is a service time under
that concurrency, not an open-loop arrival latency.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.api.stores import SERVERS, rate_limit_store  # noqa: E402  (the test's own store, on loopback)
from utm.loopback import free_port  # noqa: E402

RESULTS = ROOT / "bench" / "results" / "api.json"
UTM = [str(Path(sys.executable).with_name("utm"))]  # the console script beside this interpreter

RADIUS_BODY = {
    "ownship": {"r_m": 5, "l": 5, "v_m": 10, "b": 3, "v_b": 3},
    "obstacle": {"r_o": 10, "v_o": 5, "b_o": 1, "v_bo": 1},
    "link": {"T_s": 0.01, "tau_dm": 1, "theta_m": 0.1},
}

# The Lua `done` hook prints one JSON line the script parses (wrk's own text output is for humans).
LUA_DONE = r"""
done = function(summary, latency, requests)
  local e = summary.errors
  io.write(string.format(
    'WRK_JSON {"requests":%d,"duration_us":%d,"non_2xx":%d,"connect_errors":%d,"read_errors":%d,' ..
    '"write_errors":%d,"timeouts":%d,"latency_mean_us":%.1f,"latency_p50_us":%d,"latency_p90_us":%d,' ..
    '"latency_p99_us":%d,"latency_max_us":%d}\n',
    summary.requests, summary.duration, e.status, e.connect, e.read, e.write, e.timeout,
    latency.mean, latency:percentile(50), latency:percentile(90), latency:percentile(99), latency.max))
end
"""


def lua_post(path: str, bodies: list[str], secret: str | None) -> str:
    """A wrk script that POSTs ``bodies`` to ``path`` in turn, with the bearer key."""
    quoted = ",\n".join(json.dumps(b) for b in bodies)  # JSON strings are valid Lua strings here
    auth = f'wrk.headers["Authorization"] = "Bearer {secret}"\n' if secret else ""
    return (
        'wrk.method = "POST"\n'
        'wrk.headers["Content-Type"] = "application/json"\n'
        f"{auth}"
        f"local bodies = {{\n{quoted}\n}}\n"
        "local i = 0\n"
        "request = function()\n"
        "  i = i + 1\n"
        f'  return wrk.format(nil, "{path}", nil, bodies[(i % #bodies) + 1])\n'
        "end\n" + LUA_DONE
    )


def wait_healthy(url: str, proc: subprocess.Popen[bytes], timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode}")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url, timeout=1.0).status_code in (200, 404):
                return
        time.sleep(0.1)
    raise RuntimeError(f"server not up after {timeout} s")


@contextlib.contextmanager
def running(cmd: list[str], env: dict[str, str], health_url: str) -> Iterator[subprocess.Popen[bytes]]:
    """Start ``cmd``, wait for ``health_url``, and stop it (SIGINT, then kill) on the way out."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        wait_healthy(health_url, proc)
        yield proc
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far (s), from /proc (Linux)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def tree_pids(pid: int) -> list[int]:
    """``pid`` and its descendants (a uvicorn supervisor and its workers), from /proc (Linux)."""
    out = [pid]
    with contextlib.suppress(OSError):
        for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
            out.extend(tree_pids(int(child)))
    return out


def tree_cpu_seconds(pids: list[int]) -> float:
    total = 0.0
    for pid in pids:
        with contextlib.suppress(OSError):
            total += cpu_seconds(pid)
    return total


def run_wrk(
    url: str, script: str, *, duration: int, connections: int, server_pid: int, threads: int = 1
) -> dict[str, Any]:
    """One wrk run; also the server's CPU time, since on a shared machine it may not get a whole core."""
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as f:
        f.write(script)
        path = f.name
    try:
        cmd = ["wrk", f"-t{threads}", f"-c{connections}", f"-d{duration}s", "--timeout", "5s", "-s", path, url]
        pids = tree_pids(server_pid)  # the workers too, when the server is a supervisor
        cpu0 = tree_cpu_seconds(pids)
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=duration + 60).stdout
        cpu = tree_cpu_seconds(pids) - cpu0
    finally:
        os.unlink(path)
    line = next(ln for ln in out.splitlines() if ln.startswith("WRK_JSON "))
    raw = json.loads(line.removeprefix("WRK_JSON "))
    seconds = raw["duration_us"] / 1e6
    ok = raw["requests"] - raw["non_2xx"]
    return {
        "requests": raw["requests"],
        "non_2xx": raw["non_2xx"],
        "socket_errors": raw["connect_errors"] + raw["read_errors"] + raw["write_errors"] + raw["timeouts"],
        "seconds": round(seconds, 3),
        "requests_per_s": round(raw["requests"] / seconds, 1),
        "ok_per_s": round(ok / seconds, 1),
        "latency_ms": {
            "mean": round(raw["latency_mean_us"] / 1e3, 3),
            "p50": round(raw["latency_p50_us"] / 1e3, 3),
            "p90": round(raw["latency_p90_us"] / 1e3, 3),
            "p99": round(raw["latency_p99_us"] / 1e3, 3),
            "max": round(raw["latency_max_us"] / 1e3, 3),
        },
        "connections": connections,
        "server_cpu_s": round(cpu, 2),
        "server_cpu_share": round(cpu / seconds, 2),
        "ok_per_server_cpu_s": round(ok / cpu, 1) if cpu > 0 else None,
    }


BASELINE_APP = """
import json
BODY = json.dumps({"r_v": 3.0, "r_e": 11.05, "r_s": 14.30, "r_s_plus_r_o": 24.30}).encode()

async def app(scope, receive, send):
    if scope["type"] == "lifespan":
        while True:
            message = await receive()
            if message["type"] == "lifespan.startup":
                await send({"type": "lifespan.startup.complete"})
            elif message["type"] == "lifespan.shutdown":
                await send({"type": "lifespan.shutdown.complete"})
                return
    more = True
    while more:
        message = await receive()
        more = message.get("more_body", False)
    await send({"type": "http.response.start", "status": 200, "headers": [(b"content-type", b"application/json")]})
    await send({"type": "http.response.body", "body": BODY})
"""


LIMITER_ON = "1000000/second"
"""The rate limit of the measured service: counted on every request, never reached by the load."""


def median_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run with the median ``ok_per_s`` (the lower middle one for an even count)."""
    return sorted(runs, key=lambda run: run["ok_per_s"])[(len(runs) - 1) // 2]


def limiter_summary(on_runs: list[dict[str, Any]], off_runs: list[dict[str, Any]]) -> dict[str, Any]:
    """``/v1/radius`` ok req/s with the rate limiter on and off, each run and the ratio of the medians."""
    on, off = median_run(on_runs), median_run(off_runs)
    return {
        "on_ok_per_s": [run["ok_per_s"] for run in on_runs],
        "off_ok_per_s": [run["ok_per_s"] for run in off_runs],
        "on_non_2xx": sum(run["non_2xx"] for run in on_runs),
        "median_on_ok_per_s": on["ok_per_s"],
        "median_off_ok_per_s": off["ok_per_s"],
        "median_on_p99_ms": on["latency_ms"]["p99"],
        "median_off_p99_ms": off["latency_ms"]["p99"],
        "on_over_off": round(on["ok_per_s"] / off["ok_per_s"], 3) if off["ok_per_s"] else None,
        # Requests per second of the server's own CPU: what the limiter costs, less the machine's other load.
        "on_ok_per_server_cpu_s": [run["ok_per_server_cpu_s"] for run in on_runs],
        "off_ok_per_server_cpu_s": [run["ok_per_server_cpu_s"] for run in off_runs],
        "on_over_off_per_server_cpu_s": _ratio_of_medians(on_runs, off_runs, "ok_per_server_cpu_s"),
    }


def _ratio_of_medians(on_runs: list[dict[str, Any]], off_runs: list[dict[str, Any]], key: str) -> float | None:
    on = sorted(run[key] or 0.0 for run in on_runs)[(len(on_runs) - 1) // 2]
    off = sorted(run[key] or 0.0 for run in off_runs)[(len(off_runs) - 1) // 2]
    return round(on / off, 3) if off else None


def scaling(
    data: Path,
    env: dict[str, str],
    radius_script: str,
    workers: list[int],
    args: argparse.Namespace,
    stores: dict[str, str] | None = None,
) -> dict[str, Any]:
    """``/v1/radius`` and the bare-ASGI ceiling with each number of workers, on the same registry.

    ``radius`` runs with the rate limiter off; for each of ``stores`` (kind -> ``limits`` storage URI),
    ``radius_limit_<kind>`` runs with it on (every request counted, none refused) in that one store. The
    monitor and the recorder are off, and wrk has 2 threads, for every worker count alike.
    """
    env = env | {"UTM_RATE_LIMIT": "off", "UTM_MONITOR_ENABLED": "false", "UTM_AUDIT_ENABLED": "false"}
    servers = {"radius": env} | {
        f"radius_limit_{kind}": env | {"UTM_RATE_LIMIT": LIMITER_ON, "UTM_RATE_LIMIT_STORAGE": uri}
        for kind, uri in (stores or {}).items()
    }
    rows: list[dict[str, Any]] = []
    for n in workers:
        load: dict[str, Any] = {"duration": args.duration, "connections": args.connections, "threads": 2}
        port = free_port()
        bare = [
            sys.executable, "-m", "uvicorn", "bench_baseline_app:app", "--app-dir", str(data), "--port", str(port),
            "--no-access-log", "--log-level", "warning", "--workers", str(n), "--timeout-worker-healthcheck", "60",
        ]  # fmt: skip
        with running(bare, env, f"http://127.0.0.1:{port}/") as proc:
            url = f"http://127.0.0.1:{port}"
            bare_script = lua_post("/", [json.dumps(RADIUS_BODY)], None)
            run_wrk(url, bare_script, **(load | {"duration": 1}), server_pid=proc.pid)
            row: dict[str, Any] = {"workers": n, "bare_asgi": run_wrk(url, bare_script, **load, server_pid=proc.pid)}
        for name, server_env in servers.items():
            port = free_port()
            url = f"http://127.0.0.1:{port}"
            cmd = [*UTM, "serve", "--port", str(port), "--workers", str(n)]
            with running(cmd, server_env, f"{url}/healthz") as proc:
                run_wrk(url, radius_script, **(load | {"duration": 1}), server_pid=proc.pid)  # warm-up, caches the key
                row[name] = run_wrk(url, radius_script, **load, server_pid=proc.pid)
        rows.append(row)
    one = rows[0]
    for row in rows:
        k = row["workers"] / one["workers"]
        for name in ("bare_asgi", *servers):
            row[f"{name}_speedup"] = round(row[name]["ok_per_s"] / one[name]["ok_per_s"], 3)
            row[f"{name}_efficiency"] = round(row[f"{name}_speedup"] / k, 3)
        for name in servers:
            row[f"{name}_over_bare_asgi"] = round(row[name]["ok_per_s"] / row["bare_asgi"]["ok_per_s"], 3)
            # per second of the workers' own CPU; a store's CPU is not in it (its own process, same 2 cores here)
            row[f"{name}_over_radius_per_server_cpu_s"] = round(
                (row[name]["ok_per_server_cpu_s"] or 0.0) / (row["radius"]["ok_per_server_cpu_s"] or 1.0), 3
            )
    return {"rate_limit": "off", "stores": sorted(stores or {}), "wrk_threads": 2, "cpus": os.cpu_count(), "rows": rows}


def against_ceiling(results: dict[str, Any]) -> dict[str, Any]:
    """``/v1/radius`` (with and without its fast path) as a share of the bare-ASGI ceiling of the same run.

    Two ratios: of ok requests per wall second, and per second of the server's own CPU, the fairer one on a
    loaded machine (a server that gets half a core answers half as many requests per wall second).
    """
    base = results["baseline_bare_asgi"]
    out: dict[str, Any] = {}
    for name, key in (("radius", "radius"), ("radius_without_fast_path", "radius_without_fast_path")):
        run = results[key]
        out[f"{name}_per_wall_s"] = round(run["ok_per_s"] / base["ok_per_s"], 3)
        per_cpu = run["ok_per_server_cpu_s"] or 0.0
        out[f"{name}_per_server_cpu_s"] = round(per_cpu / (base["ok_per_server_cpu_s"] or 1.0), 3)
    return out


def setup_registry(base: str, admin: str, n_uav: int) -> tuple[str, list[str]]:
    """An authority key and ``n_uav`` UAVs with declared links, created through the API."""
    h = {"Authorization": f"Bearer {admin}"}
    with httpx.Client(base_url=base, headers=h, timeout=30) as c:
        c.post("/v1/operators", json={"id": "bench-op", "name": "bench"}).raise_for_status()
        authority = c.post("/v1/keys", json={"role": "authority", "label": "bench"}).json()["secret"]
        ids = []
        for k in range(n_uav):
            vid = f"u{k:03d}"
            body = {"id": vid, "kind": "uav", "operator_id": "bench-op", **RADIUS_BODY["ownship"]}
            c.post("/v1/vehicles", json=body).raise_for_status()
            link = {"T_s": 0.01, "tau_dm": 1.0, "theta_m": 0.1, "b_o": 1.0, "v_bo": 1.0}
            c.post(f"/v1/vehicles/{vid}/links", json=link).raise_for_status()
            ids.append(vid)
    return authority, ids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=int, default=5, help="Seconds per load run.")
    parser.add_argument("--connections", type=int, default=16, help="Open connections for the radius runs.")
    parser.add_argument(
        "--cert-connections",
        type=int,
        default=64,
        help="Open connections for the certification run (concurrent issuers; more share each commit).",
    )
    parser.add_argument(
        "--uavs", type=int, default=20, help="Vehicles whose pairs the certification run cycles through."
    )
    parser.add_argument(
        "--rounds", type=int, default=3, help="Radius runs per server, rate limiter on and off, alternating."
    )
    parser.add_argument(
        "--workers",
        default="",
        help="Also measure these worker counts, e.g. 1,2 (needs --database-url: several workers need PostgreSQL).",
    )
    parser.add_argument(
        "--shared-stores",
        default="",
        help=f"With --workers: also measure the rate limiter on each of these stores ({','.join(sorted(SERVERS))}),"
        " each started on loopback.",
    )
    parser.add_argument(
        "--database-url",
        default=None,
        help="Run against this registry (an EMPTY PostgreSQL database) instead of a fresh SQLite file.",
    )
    args = parser.parse_args()
    workers = [int(w) for w in args.workers.split(",") if w.strip()]
    kinds = [k.strip() for k in args.shared_stores.split(",") if k.strip()]
    if any(k not in SERVERS for k in kinds):
        sys.exit(f"--shared-stores: each one of {', '.join(sorted(SERVERS))}")
    if any(w > 1 for w in workers) and not args.database_url:
        sys.exit("--workers above 1 needs --database-url (an empty PostgreSQL database)")
    if shutil.which("wrk") is None:
        sys.exit("wrk is not installed: run `apt-get install -y wrk` (Debian) and try again")

    data = Path(tempfile.mkdtemp(prefix="utm-bench-api-"))
    # The API alone: the monitor (which `utm serve` also starts) would share the worker's core.
    env = os.environ | {"UTM_DATA_DIR": str(data), "UTM_MONITOR_ENABLED": "false", "UTM_BUS_DEV": "1"}
    env["UTM_RATE_LIMIT"] = LIMITER_ON
    env.pop("UTM_DATABASE_URL", None)
    if args.database_url:
        env["UTM_DATABASE_URL"] = args.database_url
        subprocess.run([*UTM, "db", "upgrade"], env=env, capture_output=True, check=True)
    results: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "settings": {
            "duration_s": args.duration,
            "connections": args.connections,
            "cert_connections": args.cert_connections,
            "workers": 1,
            "rounds": args.rounds,
            "rate_limit_on": LIMITER_ON,
            "wrk_threads": 1,
            "monitor": "disabled",
            "registry": "postgresql" if args.database_url else "sqlite file",
            "load_average_before": os.getloadavg()[0],
        },
    }
    stack = contextlib.ExitStack()
    try:
        admin = subprocess.run(
            [*UTM, "keys", "create", "--role", "admin", "--label", "bench"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()

        # Baseline: the same uvicorn (uvloop + httptools), a fixed response, no framework.
        (data / "bench_baseline_app.py").write_text(BASELINE_APP, encoding="utf-8")
        port = free_port()
        cmd = [
            sys.executable,
            "-m",
            "uvicorn",
            "bench_baseline_app:app",
            "--app-dir",
            str(data),
            "--port",
            str(port),
            "--no-access-log",
            "--log-level",
            "warning",
        ]
        # The ceiling stays up and is measured in every round, beside the service, so that the machine's load
        # drifts into both alike (one run before the others was 11 % of a core in one run, 44 % in another).
        bare_proc = stack.enter_context(running(cmd, env, f"http://127.0.0.1:{port}/"))
        bare_url, bare_script = f"http://127.0.0.1:{port}", lua_post("/", [json.dumps(RADIUS_BODY)], None)
        bare_load = {"duration": args.duration, "connections": args.connections, "server_pid": bare_proc.pid}
        run_wrk(bare_url, bare_script, **(bare_load | {"duration": 1}))  # warm-up
        bare_runs: list[dict[str, Any]] = []

        port = free_port()
        base = f"http://127.0.0.1:{port}"
        with running([*UTM, "serve", "--port", str(port)], env, f"{base}/healthz") as proc:
            load = {"duration": args.duration, "connections": args.connections, "server_pid": proc.pid}
            authority, ids = setup_registry(base, admin, args.uavs)
            script = lua_post("/v1/radius", [json.dumps(RADIUS_BODY)], authority)
            run_wrk(base, script, **(load | {"duration": 1}))  # warm-up
            off_port = free_port()
            off_base = f"http://127.0.0.1:{off_port}"
            off_env = env | {"UTM_RATE_LIMIT": "off"}
            # The route without its fast path (utm.api.fastpath), the limiter on: the "before" of issue 15.
            route_port = free_port()
            route_base = f"http://127.0.0.1:{route_port}"
            route_env = env | {"UTM_API_FAST_PATH": "false"}
            with (
                running([*UTM, "serve", "--port", str(off_port)], off_env, f"{off_base}/healthz") as off_proc,
                running([*UTM, "serve", "--port", str(route_port)], route_env, f"{route_base}/healthz") as route_proc,
            ):
                off_load = load | {"server_pid": off_proc.pid}
                route_load = load | {"server_pid": route_proc.pid}
                run_wrk(off_base, script, **(off_load | {"duration": 1}))  # warm-up
                run_wrk(route_base, script, **(route_load | {"duration": 1}))
                on_runs, off_runs, route_runs = [], [], []
                for _ in range(args.rounds):
                    off_runs.append(run_wrk(off_base, script, **off_load))
                    on_runs.append(run_wrk(base, script, **load))
                    bare_runs.append(run_wrk(bare_url, bare_script, **bare_load))
                    route_runs.append(run_wrk(route_base, script, **route_load))
            results["baseline_bare_asgi"] = median_run(bare_runs)
            results["radius"] = median_run(on_runs)
            results["rate_limiter"] = limiter_summary(on_runs, off_runs)
            results["radius_without_fast_path"] = median_run(route_runs)

            pairs = [json.dumps({"ownship_id": a, "obstacle_id": b}) for a in ids for b in ids if a != b]
            script = lua_post("/v1/certifications", pairs, authority)
            results["certifications"] = run_wrk(base, script, **(load | {"connections": args.cert_connections}))
            with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {authority}"}) as c:
                stored = c.get("/v1/certifications", params={"vehicle_id": ids[0], "limit": 1}).json()["total"]
            results["certifications"]["stored_for_first_vehicle"] = stored
        stack.close()  # the one-worker ceiling: the scaling runs start their own
        if workers:
            script = lua_post("/v1/radius", [json.dumps(RADIUS_BODY)], authority)
            stores = {kind: stack.enter_context(rate_limit_store(kind)) for kind in kinds}
            results["scaling"] = scaling(data, env, script, workers, args, stores)
    finally:
        stack.close()
        shutil.rmtree(data, ignore_errors=True)

    r, cert = results["radius"], results["certifications"]
    results["against_ceiling"] = against_ceiling(results)
    results["targets"] = {
        "radius_rps_ge_3000": r["ok_per_s"] >= 3000,
        "radius_p99_lt_20ms": r["latency_ms"]["p99"] < 20,
        "certifications_rps_ge_1000": cert["ok_per_s"] >= 1000,
        "radius_rate_limiter_on_ge_0.9x_off": results["rate_limiter"]["on_over_off"] >= 0.9,
        "radius_per_worker_ge_30pct_of_bare_asgi": results["against_ceiling"]["radius_per_server_cpu_s"] >= 0.30,
    }
    out = RESULTS.with_name("api_postgresql.json") if args.database_url else RESULTS
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
