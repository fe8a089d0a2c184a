"""Benchmark: does delivery through a secured two-router mesh survive both routers reloading their ACL together?

A bus credential issued makes every ``utm router --bus`` see a new ACL fingerprint within its 2 s poll and
close and reopen its Zenoh session.  When both routers of a mesh did so close together, under CPU load,
delivery sometimes broke for good afterwards, and routers were seen panicking inside Zenoh
(``resource.rs:486``, ``docs/results/router-panic-after-reload.log``) and staying up.  The figures and what
the routers do about it now (staggered reloads, the routing probe, the panic watch): ``docs/deployment.md``,
"A cluster on one machine".

One ``utm.cluster`` per arm (2 routers, 2 monitor workers, a throw-away PostgreSQL, no API).  Four probe
sessions stay open for the whole run, each on one router only (``only=True``): an operator's and the service's
on router-1, the same two on router-2.  Each round:

1. a new operator credential is issued; both routers reload (each one's status file names it);
2. from the moment both have reloaded, every 0.1 s the operator on router-1 puts the states of a new close pair
   of vehicles and the operator on router-2 the state of a third vehicle far away, until every probe has
   succeeded or ``--timeout`` s have passed:

   - ``r1_local``, ``r2_local``: a state put on a router reaches the service's subscriber on the same router;
   - ``r1_to_r2``, ``r2_to_r1``: a state put on one router reaches the service's subscriber on the other;
   - ``states_to_workers``: the workers' ``utm_monitor_accepted_total`` goes up;
   - ``alerts_at_r1``, ``alerts_at_r2``: both ``uncertified`` alerts of the new pair reach the service's
     subscriber on each router;
   - ``workers_live``: the cluster's own session sees both workers' liveliness tokens.

   A probe that fails is watched ``--late-s`` s longer (recovered late, or never);
3. every log of the cluster is searched for new ``panicked at`` lines (a Rust panic prints one on stderr, which
   is the log), and the routers the cluster started again (``Cluster.router_restarts``: ``utm router`` exits
   when its Zenoh no longer routes) are counted.  A round where a probe never recovered or a part stayed down
   ends that arm's cluster (the first failing round's logs are kept under
   ``bench/results/router_reload_failure/``) and a new one is started; so does every ``--cluster-rounds``-th.

Arms (``--arms``, one cluster each, alternating rounds): ``simultaneous`` (``--reload-stagger-s 0``: each
router reloads at its own next 2 s poll, as before), ``staggered`` (``utm router``'s default, one router of the
mesh at a time), ``together`` (stagger 0 and a 0.25 s poll: both reload within about 0.25 s of each other).
Load: ``--burners K`` busy loops (killed by pid at the end); ``--churn K`` client sessions per router that
declare and undeclare a liveliness token, a liveliness subscriber and a subscriber and query the tokens, in a
loop (eclipse-zenoh/zenoh#2624 is a router panic under such churn), on an airspace the workers do not watch.

    PYTHONPATH=. .venv/bin/python bench/bench_router_reload.py --rounds 300 --max-minutes 14 --burners 3 \
        --cluster-rounds 5 --arms simultaneous,staggered [--churn 1]

Writes bench/results/router_reload.json.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import importlib.metadata
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from _common import machine, write_results  # bench/ is on sys.path when a script runs

from utm.bus.deployment import Credential
from utm.cluster import Cluster, ClusterSpec
from utm.registry import operators
from utm.registry.db import unit_of_work
from utm.transport import ZenohBus
from utm.wire import VehicleState, decode_alert, encode, keys
from utm.wire.tiles import tile_of

RESULTS = Path(__file__).parent / "results" / "router_reload.json"
KEPT_LOGS = {
    "failure": Path(__file__).parent / "results" / "router_reload_failure",
    "panic": Path(__file__).parent / "results" / "router_reload_panic",
}
"""Where the logs of the first round that failed, and of the first with a panic, are kept."""
OPERATOR = "opA"
PANIC = "panicked at"
ARMS: dict[str, tuple[str, ...]] = {
    "simultaneous": ("--reload-stagger-s", "0"),  # the baseline: each router reloads at its own next poll
    # both routers see the change within 0.25 s of each other (their 2 s polls drift apart after a start)
    "together": ("--reload-stagger-s", "0", "--reload-s", "0.25"),
    "staggered": (),  # utm router's default: one router of the mesh at a time (--reload-stagger-s 5)
    "default": (),  # no extra arguments (the arm name of runs from before --reload-stagger-s existed)
}
PROBES = (
    "r1_local",
    "r2_local",
    "r1_to_r2",
    "r2_to_r1",
    "states_to_workers",
    "alerts_at_r1",
    "alerts_at_r2",
    "workers_live",
)
CHURN_AIRSPACE = "churn"
CLOSE_S = 0.2
"""Reloads closer together than this (the two routers' status files' ``opened_at``) are counted apart."""


def _spec(router_args: tuple[str, ...]) -> ClusterSpec:
    return ClusterSpec(
        workers=2,
        routers=2,
        api=False,
        env={"UTM_MONITOR_AIRSPACE_RANGE_M": "10000"},
        worker_args=("--period", "0.1"),
        ready_timeout_s=120.0,
        router_args=router_args,
    )


class Mesh:
    """One arm's cluster with its four probe sessions (operator and service, on each router alone)."""

    def __init__(self, arm: str, router_args: tuple[str, ...], base: Path, churn: int) -> None:
        self.arm = arm
        self.router_args = router_args
        self.base = base
        self.churn = churn
        self.churn_cycles = [0]
        self.starts = 0
        self.rounds_here = 0  # rounds run on the current cluster
        self.c: Cluster | None = None
        self.stack = contextlib.ExitStack()
        self.subs: dict[str, Any] = {}
        self.ops: list[Any] = []
        self.log_offsets: dict[str, int] = {}

    def start(self) -> None:
        self.starts += 1
        c = Cluster(_spec(self.router_args), self.base / f"{self.arm}-{self.starts}")
        self.c = c
        self.stack.callback(c.down)
        c.up()
        with unit_of_work(c.sessions()) as s:
            operators.create_operator(s, id=OPERATOR, name="bench")
        op = c.issue("operator", OPERATOR)
        c.wait_acl(op.common_name, timeout=60)
        c.wait_workers(set(c.workers), timeout=60)
        assert c.service is not None
        for k in (0, 1):
            self.ops.append(ZenohBus(self._session(op, k)))
            svc = ZenohBus(self._session(c.service, k))
            self.subs[f"states_r{k + 1}"] = svc.subscribe(keys.states_v3_all(c.spec.airspace))
            self.subs[f"alerts_r{k + 1}"] = svc.subscribe(keys.alerts_all(c.spec.airspace))
        stop_churn = threading.Event()
        churners = [
            threading.Thread(target=_churn, args=(c, k % 2, stop_churn, self.churn_cycles), daemon=True)
            for k in range(2 * self.churn)
        ]
        for t in churners:
            t.start()

        def stop() -> None:  # first on the stack's way out: before the sessions and the cluster go
            stop_churn.set()
            for t in churners:
                t.join(timeout=10)

        self.stack.callback(stop)
        self.rounds_here = 0
        self._mark_logs()

    def _session(self, credential: Credential, router: int) -> Any:
        assert self.c is not None
        return self.stack.enter_context(self.c.client(credential, prefer=router, only=True))

    def stop(self) -> None:
        self.stack.close()
        self.stack = contextlib.ExitStack()
        self.subs, self.ops, self.c = {}, [], None

    def _mark_logs(self) -> None:
        assert self.c is not None
        self.log_offsets = {p.name: p.stat().st_size for p in self.c.logs.glob("*.log")}

    def new_panics(self) -> dict[str, list[str]]:
        """The ``panicked at`` lines each log gained since the last call."""
        assert self.c is not None
        found: dict[str, list[str]] = {}
        for p in sorted(self.c.logs.glob("*.log")):
            with p.open("rb") as f:
                f.seek(self.log_offsets.get(p.name, 0))
                text = f.read().decode(errors="replace")
            lines = [line.strip()[:300] for line in text.splitlines() if PANIC in line]
            if lines:
                found[p.name] = lines
        self._mark_logs()
        return found

    def _status(self, name: str) -> dict[str, Any]:
        assert self.c is not None
        try:
            return dict(json.loads((self.c.logs / f"{name}.json").read_text()))
        except (OSError, ValueError):
            return {}  # being rewritten, or the router is starting again

    def reload(self, timeout: float = 40.0) -> dict[str, Any]:
        """Issue a credential and wait until both routers have reopened their session with it in their ACL (a
        router started again by the cluster counts once its new session has it)."""
        assert self.c is not None
        names = [r.name for r in self.c.routers]
        restarts0 = sum(len(v) for v in self.c.router_restarts.values())
        t0 = time.monotonic()
        cn = self.c.issue("operator", OPERATOR).common_name
        while not all(cn in self._status(n).get("common_names", ()) for n in names):
            if time.monotonic() - t0 > timeout:
                return {"reloaded": False, "status": {n: self._status(n).get("generation") for n in names}}
            time.sleep(0.02)
        stamps = [dt.datetime.fromisoformat(self._status(n)["opened_at"]).timestamp() for n in names]
        return {
            "reloaded": True,
            "issue_to_both_reloaded_s": round(time.monotonic() - t0, 3),
            "reload_skew_s": round(abs(stamps[0] - stamps[1]), 3),
            "generations": [self._status(n).get("generation") for n in names],
            "router_restarts_before": restarts0,
        }

    def accepted(self) -> float:
        import httpx
        from prometheus_client.parser import text_string_to_metric_families

        assert self.c is not None
        total = 0.0
        for port in self.c.worker_metrics.values():
            try:
                text = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=2.0).text
            except httpx.HTTPError:
                continue
            total += sum(
                s.value for f in text_string_to_metric_families(text) for s in f.samples
                if s.name == "utm_monitor_accepted_total"
            )  # fmt: skip
        return total

    def probe(self, n: int, timeout: float, late_s: float) -> tuple[dict[str, float | None], dict[str, Any]]:
        """Seconds from now until each probe first succeeded (``None``: not within ``timeout + late_s``), and
        what the cluster's session last saw alive (and the errors of its queries)."""
        c = self.c
        assert c is not None
        air = c.spec.airspace
        lat, lon = c.spec.lat0 + 0.01, c.spec.lon0 + 0.01
        far = (c.spec.lat0 - 0.03, c.spec.lon0 - 0.03)
        a, b, d = f"r{n}a", f"r{n}b", f"r{n}far"
        pubs = {v: self.ops[0].publisher(keys.state_key_v3(air, OPERATOR, tile_of(lat, lon), v)) for v in (a, b)}
        pubs[d] = self.ops[1].publisher(keys.state_key_v3(air, OPERATOR, tile_of(*far), d))
        for s in self.subs.values():
            s.drain()
        got: dict[str, float | None] = dict.fromkeys(PROBES)
        alerts: dict[str, set[str]] = {"alerts_at_r1": set(), "alerts_at_r2": set()}
        want = {f"{a}->{b}", f"{b}->{a}"}
        t0 = time.monotonic()
        accepted0 = self.accepted()
        stop = threading.Event()
        seen: dict[str, Any] = {"live": [], "errors": []}

        def slow_probes() -> None:  # the metrics and the liveliness query block for up to 2 s each
            while not stop.is_set():
                try:
                    if got["workers_live"] is None:
                        seen["live"] = sorted(c.live_workers())
                        if set(seen["live"]) >= set(c.workers):
                            got["workers_live"] = time.monotonic() - t0
                    if got["states_to_workers"] is None and self.accepted() > accepted0:
                        got["states_to_workers"] = time.monotonic() - t0
                except Exception as exc:  # a query refused while the session reconnects: try again
                    seen["errors"].append(repr(exc)[:200])
                stop.wait(0.1)

        watcher = threading.Thread(target=slow_probes, daemon=True)
        watcher.start()
        seq = 0
        try:
            while any(v is None for v in got.values()) and time.monotonic() - t0 < timeout + late_s:
                now = time.time_ns()
                for k, v in enumerate((a, b)):
                    pubs[v].put(encode(VehicleState(v, seq, now, lat + 0.0001 * k, lon, 300.0, 0, 0, 0)))
                pubs[d].put(encode(VehicleState(d, seq, now, far[0], far[1], 300.0, 0, 0, 0)))
                seq += 1
                time.sleep(0.1)
                elapsed = time.monotonic() - t0
                for k in (1, 2):
                    for s in self.subs[f"states_r{k}"].drain():
                        vid = s.key.rsplit("/", 1)[-1]
                        origin = 2 if vid == d else 1 if vid in (a, b) else 0
                        probe = f"r{k}_local" if origin == k else f"r{origin}_to_r{k}" if origin else ""
                        if probe and got[probe] is None:
                            got[probe] = elapsed
                    for s in self.subs[f"alerts_r{k}"].drain():
                        al = decode_alert(s.payload)
                        if al.kind == "uncertified":
                            alerts[f"alerts_at_r{k}"].add(f"{al.ownship_id}->{al.obstacle_id}")
                    if got[f"alerts_at_r{k}"] is None and want <= alerts[f"alerts_at_r{k}"]:
                        got[f"alerts_at_r{k}"] = elapsed
        finally:
            stop.set()
            watcher.join()
            for p in pubs.values():
                p.close()
        seen["errors"] = sorted(set(seen["errors"]))
        return {k: None if v is None else round(v, 3) for k, v in got.items()}, seen

    def keep_logs(self, where: Path, record: dict[str, Any], offsets: dict[str, int]) -> None:
        """Copy the routers' and workers' logs from a little before the round, trimmed (under 200 KB in all)."""
        assert self.c is not None
        shutil.rmtree(where, ignore_errors=True)
        where.mkdir(parents=True)
        for p in sorted(self.c.logs.glob("*.log")):
            if not p.name.startswith(("router-", "worker-")):
                continue
            with p.open("rb") as f:
                f.seek(max(0, offsets.get(p.name, 0) - 8_000))
                text = f.read(60_000 if p.name.startswith("router-") else 20_000).decode(errors="replace")
            (where / p.name).write_text(text)
        (where / "round.json").write_text(json.dumps(record, indent=2) + "\n")


def _churn(c: Cluster, router: int, stop: threading.Event, counts: list[int]) -> None:
    """Declare and undeclare a liveliness token, a liveliness subscriber and a subscriber, and query the tokens,
    over and over."""
    assert c.service is not None
    n = 0
    while not stop.is_set():
        try:
            with c.client(c.service, prefer=router, only=True) as s:
                while not stop.is_set():
                    token = s.liveliness().declare_token(keys.worker_token(CHURN_AIRSPACE, f"c{router}-{n}"))
                    lsub = s.liveliness().declare_subscriber(keys.workers_all(CHURN_AIRSPACE), lambda _s: None)
                    sub = s.declare_subscriber(keys.states_v3_all(CHURN_AIRSPACE), lambda _s: None)
                    for _reply in s.liveliness().get(keys.workers_all(CHURN_AIRSPACE), timeout=1.0):
                        pass  # a liveliness query: the routers answer it from their token tables
                    time.sleep(0.01)
                    for x in (sub, lsub, token):
                        x.undeclare()
                    n += 1
                    counts[0] += 1
        except Exception:  # a session refused while its router reloads: open another one
            time.sleep(0.1)


def _summary(rounds: list[dict[str, Any]]) -> dict[str, Any]:
    failed = [r for r in rounds if r["failed"]]
    by_kind = {p: sum(1 for r in failed if p in r["failed"]) for p in PROBES}
    rec = sorted(r["recovered_s"] for r in rounds if r["recovered_s"] is not None and not r["failed"])
    close = [r for r in rounds if r.get("reload_skew_s", 1e9) < CLOSE_S]
    apart = [r for r in rounds if r.get("reload_skew_s", 0.0) >= CLOSE_S]
    return {
        "rounds": len(rounds),
        "delivered": len(rounds) - len(failed),
        "failed": len(failed),
        "failure_rate": round(len(failed) / len(rounds), 3) if rounds else None,
        "failures_by_kind": {k: v for k, v in by_kind.items() if v},
        "never_recovered": sum(1 for r in failed if r["never"]),
        "rounds_with_panic": sum(1 for r in rounds if r["panics"]),
        "panic_lines": sorted({line for r in rounds for lines in r["panics"].values() for line in lines}),
        "router_exited": sum(1 for r in rounds if r["exited"]),
        "router_restarts": sum(r.get("router_restarts", 0) for r in rounds),
        "recovery_s": {
            "n": len(rec),
            "median": round(statistics.median(rec), 3) if rec else None,
            "p90": rec[int(0.9 * (len(rec) - 1))] if rec else None,
            "max": rec[-1] if rec else None,
        },
        "by_reload_skew": {
            f"under {CLOSE_S} s": {"rounds": len(close), "failed": sum(1 for r in close if r["failed"])},
            f"{CLOSE_S} s or more": {"rounds": len(apart), "failed": sum(1 for r in apart if r["failed"])},
        },
        "failed_rounds": [
            {k: r.get(k) for k in ("round", "cluster", "round_on_cluster", "reload_skew_s", "load", "failed", "never")}
            | {"panicked": sorted(r["panics"]), "router_restarts": r.get("router_restarts", 0)}
            for r in failed
        ],
        "reload_skew_s_median": round(statistics.median(r["reload_skew_s"] for r in rounds if "reload_skew_s" in r), 3)
        if any("reload_skew_s" in r for r in rounds)
        else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30, help="rounds per arm")
    parser.add_argument("--burners", type=int, default=3, help="busy-loop processes for load")
    parser.add_argument("--churn", type=int, default=0, help="declare/undeclare churn sessions per router")
    parser.add_argument("--arms", default="simultaneous,staggered", help=f"comma-separated, of {sorted(ARMS)}")
    parser.add_argument("--router-args", default="", help="extra utm router arguments for every arm")
    parser.add_argument("--timeout", type=float, default=10.0, help="s after both reloads for every probe")
    parser.add_argument("--late-s", type=float, default=20.0, help="s more to watch a failing probe")
    parser.add_argument("--cluster-rounds", type=int, default=0, help="a new cluster after this many rounds (0: never)")
    parser.add_argument("--gap", type=float, default=1.0, help="s between rounds")
    parser.add_argument("--max-minutes", type=float, default=15.0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a kill by pid still stops what was started
    load_before = list(os.getloadavg())
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    t_start = time.monotonic()
    arms = [a for a in args.arms.split(",") if a]
    extra = tuple(args.router_args.split())
    base = Path(tempfile.mkdtemp(prefix="bench-router-reload-"))
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.burners)]
    meshes = [Mesh(a, ARMS[a] + extra, base, args.churn) for a in arms]
    rounds: dict[str, list[dict[str, Any]]] = {a: [] for a in arms}
    kept: dict[str, str] = {}
    try:
        for m in meshes:
            m.start()
        for n in range(1, args.rounds + 1):
            if time.monotonic() - t_start > args.max_minutes * 60:
                print(f"stopping before round {n}: --max-minutes {args.max_minutes} reached")
                break
            for m in meshes:
                assert m.c is not None
                offsets = dict(m.log_offsets)
                record: dict[str, Any] = {"round": n, "cluster": m.starts, "round_on_cluster": m.rounds_here + 1}
                record["load"] = os.getloadavg()[0]
                record |= m.reload()
                got, seen = m.probe(n, args.timeout, args.late_s) if record["reloaded"] else (dict.fromkeys(PROBES), {})
                record["probes_s"] = got
                record["cluster_saw_alive"] = seen
                record["failed"] = [p for p, v in got.items() if v is None or v > args.timeout]
                record["never"] = [p for p, v in got.items() if v is None]
                ok = [v for v in got.values() if v is not None]
                record["recovered_s"] = max(ok) if len(ok) == len(got) else None
                record["panics"] = m.new_panics()
                record["exited"] = m.c.exited()
                record["router_restarts"] = sum(len(v) for v in m.c.router_restarts.values())
                record["router_restarts"] -= record.get("router_restarts_before", 0)
                rounds[m.arm].append(record)
                status = "ok" if not record["failed"] else f"FAILED {record['failed']} (never: {record['never']})"
                print(
                    f"[{m.arm}] round {n}: {status}, recovered {record['recovered_s']} s, "
                    f"skew {record.get('reload_skew_s')} s, load {record['load']:.1f}, panics {record['panics']}",
                    flush=True,
                )
                for what, happened in (("failure", record["failed"]), ("panic", record["panics"])):
                    if happened and what not in kept:
                        m.keep_logs(KEPT_LOGS[what], record, offsets)
                        kept[what] = str(KEPT_LOGS[what].relative_to(Path(__file__).parent.parent))
                m.rounds_here += 1
                if record["never"] or record["exited"] or m.rounds_here == args.cluster_rounds:
                    m.stop()
                    m.start()
            time.sleep(args.gap)
    finally:
        for m in meshes:
            m.stop()
        for p in burners:
            p.kill()
            p.wait()
        shutil.rmtree(base, ignore_errors=True)
    doc = {
        "benchmark": "router_reload",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "zenoh": importlib.metadata.version("eclipse-zenoh"),
        "git_commit": commit,
        "burners": args.burners,
        "churn_sessions_per_router": args.churn,
        "churn_cycles": sum(m.churn_cycles[0] for m in meshes),
        "cluster_rounds": args.cluster_rounds,
        "timeout_s": args.timeout,
        "late_s": args.late_s,
        "minutes": round((time.monotonic() - t_start) / 60, 1),
        "kept_logs": kept,
        "arms": {
            m.arm: {"router_args": list(m.router_args), "clusters_started": m.starts, **_summary(rounds[m.arm])}
            for m in meshes
        },
        "every_round": rounds,
        **machine(load_before),
    }
    write_results(args.out, doc)


if __name__ == "__main__":
    main()
