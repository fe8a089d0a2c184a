"""Benchmark: persisted certification in the registry, on SQLite and (if given) PostgreSQL.

Measures, per back end, in one run:

- certifying every directed pair of an ``--n``-vehicle fleet (999,000 pairs
  for 1,000) with :func:`certify_fleet_bulk`, side by side with the core
  compute alone (:func:`utm.core.certify_fleet`, the baseline) and with
  reissuing (which supersedes every previous row first);
- the ORM path :func:`certify_fleet` against the bulk path on a smaller fleet;
- single-pair certification as ``POST /v1/certifications`` does it, one
  committed unit of work per certificate (target in issue 2: 1,000/s),
  and the same certificates grouped 50 to a transaction with ``certify_many``;
- ``in_force_at`` look-ups against the full certificate table;
- with ``--signing``, only: bulk fleet certification with every certificate
  signed as a JWS (ES256, :mod:`utm.signing`) against the same without
  signing, two fleets of the same parameters in the same run; written to
  bench/results/registry_signing.json.

    .venv/bin/python bench/bench_registry.py [--n 1000] [--single 1000] [--postgres-url URL]
    .venv/bin/python bench/bench_registry.py --signing [--n 300]

PostgreSQL defaults to ``UTM_TEST_POSTGRES_URL`` when set; each run uses a
fresh schema and drops it.  Writes bench/results/registry.json.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import statistics
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import Engine, create_engine, func, make_url, select, text

from utm.core import certify_fleet as core_certify_fleet
from utm.registry import certificates, links, operators, vehicles
from utm.registry.certification import certify_fleet, certify_fleet_bulk, certify_many, certify_pair
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import Certificate, Operator
from utm.registry.snapshot import load_fleet

RESULTS = Path(__file__).parent / "results" / "registry.json"
SIGNING_RESULTS = Path(__file__).parent / "results" / "registry_signing.json"
T0 = dt.datetime(2026, 6, 1, 8, 0, tzinfo=dt.UTC)
DAY = dt.timedelta(days=1)


@contextmanager
def sqlite_engine() -> Iterator[tuple[Engine, Path]]:
    with tempfile.TemporaryDirectory(prefix="utm-bench-") as d:
        path = Path(d) / "utm.sqlite3"
        eng = create_engine_for(f"sqlite:///{path}")
        try:
            yield eng, path
        finally:
            eng.dispose()


@contextmanager
def postgres_engine(base_url: str) -> Iterator[tuple[Engine, None]]:
    schema = f"utm_bench_{uuid.uuid4().hex[:10]}"
    admin = create_engine(base_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    eng = create_engine_for(make_url(base_url).update_query_dict({"options": f"-csearch_path={schema}"}))
    try:
        yield eng, None
    finally:
        eng.dispose()
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


def seed(engine: Engine, n: int, prefix: str, seed: int = 1) -> list[str]:
    """``n`` UAVs with varied parameters and one declared link each."""
    rng = np.random.default_rng(seed)
    ids = [f"{prefix}{k:05d}" for k in range(n)]
    with unit_of_work(session_factory(engine)) as s:
        if s.get(Operator, "bench") is None:
            operators.create_operator(s, id="bench", name="Benchmark fleet", now=T0)
        for vid in ids:
            vehicles.create_vehicle(
                s,
                id=vid,
                operator_id="bench",
                kind="uav",
                now=T0,
                r_m=float(rng.uniform(0.2, 5.0)),
                l=float(rng.uniform(1.0, 6.0)),
                v_m=float(rng.uniform(2.0, 20.0)),
                b=float(rng.uniform(0.0, 3.0)),
                v_b=float(rng.uniform(0.0, 1.0)),
            )
            links.declare_link(
                s,
                vehicle_id=vid,
                source="bench",
                now=T0,
                T_s=float(rng.choice([0.01, 0.1, 1.0])),
                tau_dm=float(rng.uniform(0.0, 2.0)),
                theta_m=float(rng.uniform(0.0, 0.3)),
                b_o=float(rng.uniform(0.0, 3.0)),
                v_bo=float(rng.uniform(0.0, 1.0)),
            )
    return ids


CPU: dict[str, float] = {}
"""Process CPU seconds of the last :func:`timed` call, keyed "last" (the machine may be shared)."""


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    """Wall seconds and result of ``fn()``; this process's CPU seconds go to ``CPU["last"]``."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    out = fn()
    CPU["last"] = time.process_time() - c0
    return time.perf_counter() - t0, out


def run_backend(engine: Engine, path: Path | None, args: argparse.Namespace) -> dict[str, Any]:
    factory = session_factory(engine)
    upgrade_to_head(engine)
    out: dict[str, Any] = {"backend": engine.dialect.name}

    seed_s, ids = timed(lambda: seed(engine, args.n, "v"))
    out["seed_vehicles_and_links_s"] = seed_s

    with factory() as s:
        load_s, snap = timed(lambda: load_fleet(s, ids))
    core_s, radii = timed(lambda: core_certify_fleet(snap.fleet))
    pairs = int(radii.ownship.size)
    out.update(vehicles=args.n, pairs=pairs, load_fleet_s=load_s, baseline_core_compute_s=core_s)

    def bulk(now: dt.datetime) -> Any:
        with unit_of_work(factory) as s:
            return certify_fleet_bulk(s, vehicle_ids=ids, issued_by="bench", validity=DAY, now=now)

    bulk_s, summary = timed(lambda: bulk(T0))
    out.update(
        fleet_bulk_s=bulk_s,
        fleet_bulk_client_cpu_s=CPU["last"],
        fleet_bulk_rows_per_s=pairs / bulk_s,
        fleet_bulk_issued=summary.issued,
    )
    if not args.skip_reissue:
        again_s, again = timed(lambda: bulk(T0 + dt.timedelta(hours=1)))
        out.update(
            fleet_reissue_s=again_s, fleet_reissue_client_cpu_s=CPU["last"], fleet_reissue_superseded=again.superseded
        )

    # In-force look-ups on the full table (what an audit asks), random pairs.
    rng = np.random.default_rng(2)
    lookups = []
    with factory() as s:
        for _ in range(args.lookups):
            i, j = rng.choice(len(ids), size=2, replace=False)
            t0 = time.perf_counter()
            cert = certificates.in_force_at(s, ownship_id=ids[i], obstacle_id=ids[j], t=T0 + dt.timedelta(hours=2))
            lookups.append(time.perf_counter() - t0)
            assert cert is not None
        out["certificate_rows"] = int(s.scalar(select(func.count()).select_from(Certificate)) or 0)
    out["in_force_at_p50_ms"] = 1e3 * statistics.median(lookups)
    out["in_force_at_p99_ms"] = 1e3 * float(np.quantile(lookups, 0.99))

    # ORM path vs bulk path on a smaller fleet (same rows).
    small = seed(engine, args.small, "s", seed=3)
    with unit_of_work(factory) as s:
        orm_s, rows = timed(lambda: certify_fleet(s, vehicle_ids=small, issued_by="bench", validity=DAY, now=T0))
    with unit_of_work(factory) as s:
        small_bulk_s, _ = timed(
            lambda: certify_fleet_bulk(s, vehicle_ids=small, issued_by="bench", validity=DAY, now=T0 + DAY / 2)
        )
    out.update(
        small_vehicles=args.small,
        small_pairs=len(rows),
        small_orm_certify_fleet_s=orm_s,
        small_bulk_certify_fleet_s=small_bulk_s,
    )

    # One committed unit of work per certificate, as the REST endpoint does.
    pairs_1 = [(small[k % len(small)], small[(k + 1) % len(small)]) for k in range(args.single)]

    def single() -> None:
        for k, (own, obs) in enumerate(pairs_1):
            with unit_of_work(factory) as s:
                certify_pair(
                    s,
                    ownship_id=own,
                    obstacle_id=obs,
                    issued_by="bench",
                    validity=DAY,
                    now=T0 + DAY + dt.timedelta(microseconds=k),
                )

    single_s, _ = timed(single)
    out.update(
        single_certifications=args.single,
        single_per_s=args.single / single_s,
        single_per_client_cpu_s=args.single / CPU["last"],
        single_target_per_s=1000,
    )

    # The same certifications grouped 50 to a transaction (what a batching writer would do).
    def batched(batch: int = 50) -> None:
        for start in range(0, len(pairs_1), batch):
            group = list(dict.fromkeys(pairs_1[start : start + batch]))
            with unit_of_work(factory) as s:
                certify_many(
                    s,
                    pairs=group,
                    issued_by="bench",
                    validity=DAY,
                    now=T0 + 2 * DAY + dt.timedelta(microseconds=start),
                )

    batched_s, _ = timed(batched)
    out.update(batched_50_per_s=args.single / batched_s, batched_50_per_client_cpu_s=args.single / CPU["last"])
    if path is not None:
        out["sqlite_file_mb"] = sum(p.stat().st_size for p in path.parent.glob(path.name + "*")) / 1e6
    return out


def run_signing(engine: Engine, path: Path | None, args: argparse.Namespace) -> dict[str, Any]:
    """Bulk fleet certification unsigned, then signed, on two fleets seeded alike (fresh pairs each)."""
    from utm.signing import keyring
    from utm.signing.jws import KeyringSigner

    factory = session_factory(engine)
    upgrade_to_head(engine)
    out: dict[str, Any] = {"backend": engine.dialect.name, "vehicles": args.n}
    plain_ids = seed(engine, args.n, "p", seed=5)
    signed_ids = seed(engine, args.n, "q", seed=5)
    with tempfile.TemporaryDirectory(prefix="utm-bench-keys-") as d:
        keyring.init(Path(d) / "signing")
        signer = KeyringSigner(Path(d) / "signing", issuer="urn:utm:bench").signer()

        def bulk(ids: list[str], signed: bool) -> Any:
            with unit_of_work(factory) as s:
                return certify_fleet_bulk(
                    s, vehicle_ids=ids, issued_by="bench", validity=DAY, now=T0, signer=signer if signed else None
                )

        plain_s, plain = timed(lambda: bulk(plain_ids, False))
        plain_cpu = CPU["last"]
        signed_s, signed = timed(lambda: bulk(signed_ids, True))
        signed_cpu = CPU["last"]
        # the signature alone, on one record's claims, for the per-pair cost of ES256 itself
        claims = {"iss": "urn:utm:bench", "jti": "x" * 36, "r_s": 1.0, "inputs": {f"k{i}": 0.1 * i for i in range(18)}}
        k = 2000
        sign_s, _ = timed(lambda: [signer.sign(claims) for _ in range(k)])
    with factory() as s:
        jws_chars = s.scalar(select(func.avg(func.length(Certificate.jws))).where(Certificate.jws.is_not(None)))
    out.update(
        pairs=plain.issued,
        fleet_bulk_unsigned_s=plain_s,
        fleet_bulk_unsigned_client_cpu_s=plain_cpu,
        fleet_bulk_unsigned_rows_per_s=plain.issued / plain_s,
        fleet_bulk_signed_s=signed_s,
        fleet_bulk_signed_client_cpu_s=signed_cpu,
        fleet_bulk_signed_rows_per_s=signed.issued / signed_s,
        signed_over_unsigned_throughput=(signed.issued / signed_s) / (plain.issued / plain_s),
        signing_added_us_per_pair=1e6 * (signed_s - plain_s) / signed.issued,
        es256_sign_small_claims_us=1e6 * sign_s / k,
        jws_mean_chars=float(jws_chars or 0.0),
    )
    if path is not None:
        out["sqlite_file_mb"] = sum(p.stat().st_size for p in path.parent.glob(path.name + "*")) / 1e6
    return out


def main_signing(args: argparse.Namespace) -> None:
    runs = []
    if not args.no_sqlite:
        with sqlite_engine() as (eng, path):
            runs.append(run_signing(eng, path, args))
            print(json.dumps(runs[-1], indent=2), flush=True)
    if args.postgres_url:
        with postgres_engine(args.postgres_url) as (eng, _):
            runs.append(run_signing(eng, None, args))
            print(json.dumps(runs[-1], indent=2), flush=True)
    result = {
        "benchmark": "registry_signing",
        "note": "bulk fleet certification, every directed pair, signed (ES256 JWS per certificate) vs unsigned, "
        "same run; wall seconds unless *_cpu_s (this process only)",
        "load_average_at_end": os.getloadavg()[0],
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "command": f"bench/bench_registry.py --signing --n {args.n}",
        "runs": runs,
    }
    SIGNING_RESULTS.parent.mkdir(parents=True, exist_ok=True)
    SIGNING_RESULTS.write_text(json.dumps(result, indent=2) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="fleet size for the all-pairs certification")
    parser.add_argument("--small", type=int, default=100, help="fleet size for ORM vs bulk")
    parser.add_argument("--single", type=int, default=1000, help="single-pair certifications, one commit each")
    parser.add_argument("--lookups", type=int, default=500)
    parser.add_argument("--skip-reissue", action="store_true")
    parser.add_argument("--postgres-url", default=os.environ.get("UTM_TEST_POSTGRES_URL"))
    parser.add_argument("--no-sqlite", action="store_true")
    parser.add_argument("--signing", action="store_true", help="only signed vs unsigned bulk fleet certification")
    args = parser.parse_args()
    if args.signing:
        main_signing(args)
        return

    runs = []
    if not args.no_sqlite:
        with sqlite_engine() as (eng, path):
            runs.append(run_backend(eng, path, args))
            print(json.dumps(runs[-1], indent=2), flush=True)
    if args.postgres_url:
        with postgres_engine(args.postgres_url) as (eng, _):
            runs.append(run_backend(eng, None, args))
            print(json.dumps(runs[-1], indent=2), flush=True)
    result = {
        "benchmark": "registry",
        "note": "wall seconds unless *_cpu_s (this process only; PostgreSQL's server CPU is not included)",
        "load_average_at_end": os.getloadavg()[0],
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "command": "bench/bench_registry.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k in ("n", "small", "single")),
        "runs": runs,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
