"""A continent on paper: workers, routers, cores and traffic for N aircraft at f Hz, from measured per-core figures.

Nothing here is measured: it reads what ``bench_size.py`` (``--profile``,
``--subscriptions``, a size run) and ``bench_bus.py`` wrote under
``bench/results/``, applies the formulas of ``docs/scaling.md`` and prints the
estimate for a vehicle density of 1 and 25 per km² (a continent's average, a
city's), writing ``bench/results/continent.json``.

    .venv/bin/python bench/continent_estimate.py [--aircraft 10000000] [--rate 1] [--utilisation 0.5]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import h3
from _common import write_results  # bench/ is on sys.path when a script runs

from utm.monitor.workers import TileScope, airspace_regions
from utm.wire.geodesy import EnuFrame
from utm.wire.tiles import REGION_RES, TILE_RES

RESULTS = Path(__file__).parent / "results"


def _load(name: str) -> dict[str, Any]:
    return json.loads((RESULTS / name).read_text())


def halo_per_region(distance_m: float) -> tuple[float, float]:
    """Tiles outside a region within the halo of ``distance_m``, and the regions holding them, when every
    neighbouring region is another worker's (many workers, rendezvous hashing): means over the inner regions
    of a 60 km airspace."""
    frame = EnuFrame(47.0, 8.0, 0.0)
    regions = airspace_regions(frame, 60_000.0)
    scope = TileScope("w1", "estimate", frame, regions, distance_m)
    inner = [r for r in regions if set(map(str, h3.grid_disk(r, 1))) <= set(regions)]
    tiles = sum(len(scope._outside_of(r)) for r in inner) / len(inner)
    return tiles, sum(len(set(scope._outside_of(r).values())) for r in inner) / len(inner)


def inputs(distance_m: float) -> dict[str, Any]:
    """The measured inputs, each with the file and key it comes from."""
    prof = _load("size_profile.json")
    w = prof["figures"]["worker"]
    subs = _load("size_subscriptions.json")["rows"]
    lo, hi = subs[0], subs[-1]
    r0 = lo["session_put"]["cpu_us_per_sample"]
    r1 = (hi["session_put"]["cpu_us_per_sample"] - r0) / (hi["subscriptions"] - lo["subscriptions"])
    size = _load("size.json")["steps"][0]
    bus = _load("bus.json")
    pg = next(r for r in _load("size_link_rows.json")["rows"] if r["backend"] == "postgresql")
    tiles_per_region = 7 ** (TILE_RES - REGION_RES)
    halo, halo_regions = halo_per_region(distance_m)
    return {
        "c_in_us": w["decode_ingest_us_per_state"],  # size_profile.json figures.worker
        "c_ev_us": w["evaluate_us_per_track_cycle"],
        "c_lr_us": w["link_reports_us_per_track"],
        "rss_per_track_bytes": prof["rss_per_track_bytes"]["worker"],
        "c_row_us": pg["record_links"]["client_cpu_us_per_row"],  # size_link_rows.json: worker CPU per link row
        "r0_us": r0,  # size_subscriptions.json: CPU per sample with 1 subscription
        "r1_us": r1,  # ... and per extra subscription (between the first and the last row)
        "r_drop_us": lo["dropped_by_scope"]["cpu_us_per_sample"],  # ... dropped by the tile filter, 1 subscription
        "worker_base_rss_bytes": min(size["rss_idle_per_worker_bytes"]),  # size.json steps[0]
        "bytes_per_state": size["bytes_per_state"],
        "router_msgs_per_s": bus["median"]["secured"]["per_vehicle_states_per_s"],  # bus.json: 1 state per sample
        "router_bytes_per_s": bus["median"]["secured"]["batch1000_states_per_s"] * bus["bytes_per_state"],
        "region_km2": h3.average_hexagon_area(REGION_RES, "km^2"),
        "tile_km2": h3.average_hexagon_area(TILE_RES, "km^2"),
        "tiles_per_region": tiles_per_region,
        "halo_tiles_per_region": halo,
        "halo_regions_per_region": halo_regions,
        "interaction_distance_m": distance_m,
    }


def estimate(
    x: dict[str, Any],
    *,
    aircraft: float,
    rate: float,
    density: float,
    util: float,
    period: float,
    registered: float,
    per_tile: bool = False,
) -> dict[str, Any]:
    """Workers, cores, routers, traffic and PostgreSQL load for ``aircraft`` at ``density`` per km².

    A worker subscribes to its regions and the regions holding its halo tiles (``G`` per owned region at
    most), hears those regions whole and drops the tiles outside its halo; ``per_tile``: one subscription
    per halo tile instead (hearing only the halo, paying for ``H`` subscriptions per owned region).
    """
    link_publish_s, link_record_s, reload_s = 5.0, 30.0, 5.0  # ServiceConfig / MonitorSettings defaults
    h = x["halo_tiles_per_region"] / x["tiles_per_region"]  # share of a worker's tracks held for the halo
    lam = density * x["tile_km2"]  # vehicles per tile; a sample carries the states of one fleet in one tile
    per_sample = lam / -math.expm1(-lam)  # mean states of a non-empty tile (Poisson), one fleet per tile
    per_track = rate * x["c_in_us"] + x["c_ev_us"] / period + x["c_lr_us"] / link_publish_s  # µs per s

    g = x["halo_regions_per_region"]
    heard = h if per_tile else g  # states heard per owned state beyond the own: the halo, or its regions whole

    def receive(m: float) -> float:  # one worker owning m regions: receive CPU, µs per s
        own = density * x["region_km2"] * m
        subs = m * (1 + (x["halo_tiles_per_region"] if per_tile else g))
        kept = own * (1 + h) * rate / per_sample * (x["r0_us"] + x["r1_us"] * subs)
        return kept + own * (heard - h) * rate / per_sample * (x["r_drop_us"] + x["r1_us"] * subs)

    def cpu(m: float) -> float:  # one worker owning m regions, in cores
        own = density * x["region_km2"] * m
        rows = own * registered / link_record_s * x["c_row_us"]  # its registered broadcasters' measured links
        return (own * (1 + h) * per_track + receive(m) + rows) * 1e-6

    m = 1.0
    while cpu(m + 1) <= util:
        m += 1
    own = density * x["region_km2"] * m
    held = own * (1 + h)
    workers = math.ceil(aircraft / own)
    states = aircraft * rate
    msgs_in = states / per_sample
    forwards = 2 * msgs_in * (1 + heard)  # to the publisher's router, then the owner's and the halo's workers
    bytes_fw = 2 * states * x["bytes_per_state"] * (1 + heard)
    routers = math.ceil(max(forwards / x["router_msgs_per_s"], bytes_fw / x["router_bytes_per_s"]))
    return {
        "density_per_km2": density,
        "halo_share": h,
        "states_per_sample": per_sample,
        "worker_thread_us_per_track_s": per_track,
        "regions_per_worker": m,
        "aircraft_per_worker": own,
        "tracks_per_worker": held,
        "worker_cpu_cores": cpu(m),
        "one_region_fits": cpu(1.0) <= util,
        "subscriptions_per_worker": m * (1 + (x["halo_tiles_per_region"] if per_tile else g)),
        "states_heard_per_worker_per_s": own * (1 + heard) * rate,
        "receive_share_of_worker_cpu": receive(m) * 1e-6 / cpu(m),
        "link_rows_share_of_worker_cpu": own * registered / link_record_s * x["c_row_us"] * 1e-6 / cpu(m),
        "workers": workers,
        "worker_cores": workers,  # a worker is one Python process: one core at most (the GIL)
        "worker_rss_bytes": x["worker_base_rss_bytes"] + held * x["rss_per_track_bytes"],
        "cycle_s": held * (rate * period * x["c_in_us"] + x["c_ev_us"]) * 1e-6,
        "link_report_round_s": held * x["c_lr_us"] * 1e-6,
        "states_per_s": states,
        "messages_in_per_s": msgs_in,
        "bytes_in_per_s": states * x["bytes_per_state"],
        "router_forwards_per_s": forwards,
        "router_bytes_per_s": bytes_fw,
        "routers": routers,
        "per_router_messages_per_s": forwards / routers,
        "per_router_bytes_per_s": bytes_fw / routers,
        "postgres_change_feed_polls_per_s": workers / reload_s,
        "postgres_link_rows_per_s": aircraft * registered / link_record_s,
        "link_rows_per_worker_write": own * registered,
        "link_rows_write_s": own * registered * x["c_row_us"] * 1e-6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--aircraft", type=float, default=1e7)
    parser.add_argument("--rate", type=float, default=1.0, help="broadcasts per aircraft per second")
    parser.add_argument("--utilisation", type=float, default=0.5, help="share of a worker's core to plan for")
    parser.add_argument("--period", type=float, default=0.1, help="evaluation period T (s)")
    parser.add_argument("--distance", type=float, default=305.0, help="interaction distance D (m)")
    parser.add_argument("--densities", type=float, nargs="+", default=[1.0, 25.0])
    parser.add_argument("--registered", type=float, default=1.0, help="share of the aircraft in the registry")
    args = parser.parse_args()
    x = inputs(args.distance)
    rows = []
    for d in args.densities:
        kw = {"aircraft": args.aircraft, "rate": args.rate, "density": d, "util": args.utilisation}
        row = estimate(x, period=args.period, registered=args.registered, **kw)
        # what a fix would be worth: a receive path that does not grow with the subscriptions; no link rows
        flat = estimate({**x, "r1_us": 0.0}, period=args.period, registered=args.registered, **kw)
        unwritten = estimate(x, period=args.period, registered=0.0, **kw)
        both = estimate({**x, "r1_us": 0.0}, period=args.period, registered=0.0, **kw)
        tiles = estimate(x, period=args.period, registered=args.registered, per_tile=True, **kw)
        rows.append(
            {
                **row,
                "workers_with_a_subscription_per_halo_tile": tiles["workers"],
                "routers_with_a_subscription_per_halo_tile": tiles["routers"],
                "workers_if_subscriptions_cost_nothing": flat["workers"],
                "workers_without_link_rows": unwritten["workers"],
                "workers_with_neither": both["workers"],
            }
        )
    for row in rows:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()})
    doc = {"estimate": "continent on paper (docs/scaling.md)", "args": vars(args), "inputs": x, "rows": rows}
    write_results(RESULTS / "continent.json", doc)


if __name__ == "__main__":
    main()
