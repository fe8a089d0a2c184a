"""Builders for monitor tests: vehicles, certificates and observation batches in ENU."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from utm.core import Fleet, certify_pairs, separation_core
from utm.monitor import CertificateRecord, Observations, VehicleParams

T0 = 1_700_000_000_000_000_000  # ns since the epoch, an arbitrary start
S = 1_000_000_000


def uav(
    vid: str,
    *,
    r_m: float = 5.0,
    l: float = 5.0,
    v_m: float = 10.0,
    b: float = 3.0,
    v_b: float = 3.0,
    T_s: float = 0.1,
    tau_dm: float = 1.0,
    theta_m: float = 0.1,
    b_o: float = 1.0,
    v_bo: float = 1.0,
) -> VehicleParams:
    return VehicleParams(
        vid,
        True,
        radius=r_m,
        l=l,
        v_m=v_m,
        b=b,
        v_b=v_b,
        v_o=0.0,
        T_s=T_s,
        tau_dm=tau_dm,
        theta_m=theta_m,
        b_o=b_o,
        v_bo=v_bo,
    )


def obstacle(
    vid: str,
    *,
    r_o: float = 10.0,
    v_o: float = 5.0,
    T_s: float = 0.1,
    tau_dm: float = 1.0,
    theta_m: float = 0.1,
    b_o: float = 1.0,
    v_bo: float = 1.0,
) -> VehicleParams:
    return VehicleParams(vid, False, radius=r_o, v_o=v_o, T_s=T_s, tau_dm=tau_dm, theta_m=theta_m, b_o=b_o, v_bo=v_bo)


def fleet_of(vehicles: Sequence[VehicleParams]) -> Fleet:
    def arr(name: str) -> np.ndarray:
        return np.asarray([getattr(v, name) or 0.0 for v in vehicles], dtype=float)

    return Fleet(
        is_uav=np.asarray([v.is_uav for v in vehicles]),
        radius=arr("radius"),
        l=np.where(arr("l") > 0, arr("l"), 1.0),
        v_m=arr("v_m"),
        b=arr("b"),
        v_b=arr("v_b"),
        v_o=arr("v_o"),
        T_s=arr("T_s"),
        tau_dm=arr("tau_dm"),
        theta_m=arr("theta_m"),
        b_o=arr("b_o"),
        v_bo=arr("v_bo"),
    )


def certify(
    vehicles: Sequence[VehicleParams],
    own: str,
    obs: str,
    *,
    cert_id: str | None = None,
    valid_from_ns: int = 0,
    valid_until_ns: int | None = None,
    revoked: bool = False,
) -> CertificateRecord:
    """A certificate of ``own <- obs`` computed with the same pure function the registry uses."""
    ids = [v.vehicle_id for v in vehicles]
    i, j = ids.index(own), ids.index(obs)
    radii = certify_pairs(fleet_of(vehicles), [i], [j])
    o, u = vehicles[j], vehicles[i]
    S = float(separation_core(u.radius or 0.0, radii.r_o[0], radii.result.r_v[0]))
    return CertificateRecord(
        certificate_id=cert_id or f"cert-{own}-{obs}",
        ownship_id=own,
        obstacle_id=obs,
        r_s=float(radii.result.r_s[0]),
        r_o=float(radii.r_o[0]),
        T_s=float(o.T_s or 0),
        tau_dm=float(o.tau_dm or 0),
        theta_m=float(o.theta_m or 0),
        valid_from_ns=valid_from_ns,
        valid_until_ns=valid_until_ns,
        revoked=revoked,
        S=S,
        b=float(u.b or 0.0),
        b_o=float(o.b_o or 0.0),
        v_m=float(u.v_m or 0.0),
        v_o=float(radii.v_o[0]),
    )


def obs(
    rows: Sequence[tuple[str, int, int, Sequence[float], Sequence[float]]],
    recv_ns: int | None = None,
    delay_ns: int = 0,
    operator: str | Sequence[str] | None = None,
) -> Observations:
    """Batch from ``(vehicle_id, seq, send_ns, pos, vel)`` tuples; receive time = send + delay unless given.

    ``operator``: the operator chunk of the key(s) they arrived on (one for all, or one per row);
    ``None`` builds in-process observations without one (no ownership check).
    """
    ids = [r[0] for r in rows]
    seq = np.asarray([r[1] for r in rows], dtype=np.int64)
    send = np.asarray([r[2] for r in rows], dtype=np.int64)
    recv = np.full(len(rows), recv_ns, dtype=np.int64) if recv_ns is not None else send + delay_ns
    pos = np.asarray([r[3] for r in rows], dtype=float).reshape(-1, 3)
    vel = np.asarray([r[4] for r in rows], dtype=float).reshape(-1, 3)
    ops = None if operator is None else [operator] * len(rows) if isinstance(operator, str) else list(operator)
    return Observations(ids, seq, send, recv, pos, vel, ops)
