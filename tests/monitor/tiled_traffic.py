"""Recorded traffic for the tile tests and the scaling benchmark: head-on encounters spread over regions.

Every encounter is a pair of UAVs flying towards each other at ``speed`` m/s,
``lateral`` m abeam, meeting at ``t_meet`` s: the held-age threshold is
crossed (violation) and left (clear) once per encounter, both directions.
Some encounters are centred on a region border (the ownship crosses it while
the conflict is open) and some on a tile border.  The states are plain
:class:`utm.wire.VehicleState`; :func:`publications` puts each tick on the v2
keys (one batch per operator) and on the v3 keys (one batch per operator and
tile), the same bytes for a single monitor and for the workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import h3
import numpy as np

from tests.monitor.helpers import certify, uav
from utm.monitor import CertificateRecord, VehicleParams
from utm.wire import StateBatch, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame
from utm.wire.tiles import REGION_RES, split_by_tile

OPERATOR = "op-tiles"
FLEET = "fleet"


@dataclass(frozen=True)
class Encounter:
    a: str
    b: str
    center: tuple[float, float]  # ENU east, north (m)
    heading: float  # rad, a flies along it, b against it


@dataclass
class Traffic:
    frame: EnuFrame
    encounters: list[Encounter]
    vehicles: list[VehicleParams]
    certificates: list[CertificateRecord]
    speed: float
    lateral: float
    t_meet: float
    extra: int = 0  # background vehicles without conflicts (scaling benchmark)

    def positions(self, t: float) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Ids, ENU positions and velocities at ``t`` s."""
        ids: list[str] = []
        pos: list[tuple[float, float, float]] = []
        vel: list[tuple[float, float, float]] = []
        d = self.speed * (t - self.t_meet)
        for e in self.encounters:
            ux, uy = math.cos(e.heading), math.sin(e.heading)
            px, py = -uy * self.lateral / 2, ux * self.lateral / 2
            cx, cy = e.center
            ids += [e.a, e.b]
            pos += [(cx + ux * d + px, cy + uy * d + py, 100.0), (cx - ux * d - px, cy - uy * d - py, 100.0)]
            vel += [(ux * self.speed, uy * self.speed, 0.0), (-ux * self.speed, -uy * self.speed, 0.0)]
        rng = np.random.default_rng(7)
        if self.extra:
            base = rng.uniform(-20_000, 20_000, size=(self.extra, 2))
            hd = rng.uniform(0, 2 * math.pi, size=self.extra)
            for k in range(self.extra):
                ids.append(f"x{k}")
                vx, vy = math.cos(hd[k]) * self.speed, math.sin(hd[k]) * self.speed
                pos.append((base[k, 0] + vx * t, base[k, 1] + vy * t, 300.0))
                vel.append((vx, vy, 0.0))
        return ids, np.asarray(pos, dtype=float).reshape(-1, 3), np.asarray(vel, dtype=float).reshape(-1, 3)

    def states(self, t: float, seq: int, send_ns: int) -> list[VehicleState]:
        ids, pos, vel = self.positions(t)
        lat, lon, alt = self.frame.to_geodetic(pos)
        return [
            VehicleState(vid, seq, send_ns, float(lat[k]), float(lon[k]), float(alt[k]), *map(float, vel[k]))
            for k, vid in enumerate(ids)
        ]


def _enu_of(frame: EnuFrame, lat: float, lon: float) -> tuple[float, float]:
    e = frame.to_enu(np.asarray([lat]), np.asarray([lon]), np.asarray([0.0]))
    return float(e[0][0]), float(e[0][1])


def make_traffic(
    frame: EnuFrame,
    *,
    n_spread: int = 6,
    n_border: int = 4,
    speed: float = 10.0,
    lateral: float = 5.0,
    t_meet: float = 4.0,
    spread_m: float = 18_000.0,
    extra: int = 0,
    prefix: str = "",
    seed: int = 1234,
    border_edges: range | None = None,
    certified: bool = True,
) -> Traffic:
    """``n_spread`` encounters at random places, ``n_border`` centred on region borders (crossing them)."""
    rng = np.random.default_rng(seed)
    encounters: list[Encounter] = []
    for k in range(n_spread):
        c = rng.uniform(-spread_m, spread_m, size=2)
        heading = float(rng.uniform(0, 2 * math.pi))
        encounters.append(Encounter(f"{prefix}s{k}a", f"{prefix}s{k}b", (float(c[0]), float(c[1])), heading))
    origin = h3.latlng_to_cell(frame.lat0, frame.lon0, REGION_RES)
    edges = list(h3.origin_to_directed_edges(origin))
    for k in border_edges if border_edges is not None else range(n_border):
        (la1, lo1), (la2, lo2) = h3.directed_edge_to_boundary(edges[k % len(edges)])[:2]
        mid = _enu_of(frame, (la1 + la2) / 2, (lo1 + lo2) / 2)
        c_own = _enu_of(frame, *h3.cell_to_latlng(origin))
        # fly across the border: heading from the origin region's centre through the edge's midpoint
        heading = math.atan2(mid[1] - c_own[1], mid[0] - c_own[0])
        encounters.append(Encounter(f"{prefix}r{k}a", f"{prefix}r{k}b", mid, heading))
    vehicles: list[VehicleParams] = []
    for e in encounters:
        vehicles += [_uav(e.a), _uav(e.b)]
    certs: list[CertificateRecord] = []
    for e in encounters if certified else []:
        pair = [_uav(e.a), _uav(e.b)]
        certs += [certify(pair, e.a, e.b), certify(pair, e.b, e.a)]
    for k in range(extra):
        vehicles.append(_uav(f"x{k}"))
    return Traffic(frame, encounters, vehicles, certs, speed, lateral, t_meet, extra)


def _uav(vid: str) -> VehicleParams:
    v = uav(vid, v_m=15.0, T_s=0.1, tau_dm=0.3, theta_m=0.05)
    return VehicleParams(**{**v.__dict__, "operator_id": OPERATOR})


def publications(airspace_v2: str, airspace_v3: str, states: list[VehicleState]) -> list[tuple[str, bytes]]:
    """(key, payload) of one tick: one v2 batch for the single monitor, one v3 batch per tile for the workers."""
    out = [(keys.batch_key(airspace_v2, OPERATOR, FLEET), encode(StateBatch(FLEET, states)))]
    by_tile = split_by_tile(states, [(s.lat, s.lon) for s in states])
    for tile, group in sorted(by_tile.items()):
        out.append((keys.batch_key_v3(airspace_v3, OPERATOR, tile, FLEET), encode(StateBatch(FLEET, group))))
    return out
