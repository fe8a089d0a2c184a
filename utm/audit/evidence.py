"""What a recording holds, sorted into arrays: broadcasts, ground truth, alerts, link reports, certificates.

:func:`collect` reads a recording once and returns :class:`Evidence`, the
input of the report (:mod:`utm.audit.report`).  Positions are converted to
the recording's ENU frame (metres) in one vectorised call.
"""

from __future__ import annotations

import logging
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import numpy.typing as npt

from utm.audit.reading import RecordingInfo, iter_recording, read_info
from utm.audit.records import CertificateEvent, RecorderStatus, RegistryLoad
from utm.errors import DomainError
from utm.wire import Alert, LinkReport, Rejection, VehicleState, WireDecodeError, decode, decode_batch, decode_state

__all__ = ["Certificate", "Evidence", "Track", "collect"]

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Track:
    """The received states of one vehicle in receive order: times ns, ``pos``/``vel`` ``(n, 3)`` ENU (m, m/s)."""

    recv_ns: IntArray
    send_ns: IntArray
    seq: IntArray
    pos: FloatArray
    vel: FloatArray

    def __len__(self) -> int:
        return int(self.recv_ns.shape[0])


@dataclass
class Certificate:
    """A certificate of ``ownship <- obstacle`` and when it was in force (ns; ``None`` = before/after the file).

    ``inputs`` carries the paper's symbols as stored (``l``, ``r_m``,
    ``r_o``, ``T_s``, ``tau_dm``, ``theta_m`` ...), so the report can
    re-evaluate ``||e_o||`` and audit the link against what was certified.
    """

    certificate_id: str
    ownship_id: str
    obstacle_id: str
    r_s: float
    r_s_plus_r_o: float
    inputs: dict[str, Any]
    in_force_from_ns: int | None
    in_force_until_ns: int | None = None
    ended_by: str = ""

    def value(self, name: str) -> float | None:
        """An input by its paper name, or ``None`` when the certificate does not say."""
        v = self.inputs.get(name)
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None

    @property
    def age_bound_s(self) -> float | None:
        """Formula 2's bound on the held age, ``tau_dm + (n_max + 1) T_s`` (s); ``None`` without ``n_max``."""
        n, tau, T = self.value("n_max"), self.value("tau_dm"), self.value("T_s")
        return None if n is None or tau is None or T is None else tau + (n + 1.0) * T


@dataclass
class Evidence:
    """Everything the report needs, from one recording."""

    info: RecordingInfo
    tracks: dict[str, Track]
    truth: dict[str, Track]
    alerts: list[tuple[int, Alert]]
    link_reports: dict[str, list[LinkReport]]
    certificates: dict[str, Certificate]
    rejections: Counter[str]
    undecodable: Counter[str]
    heartbeats: list[RecorderStatus]
    vehicles: dict[str, dict[str, Any]] = field(default_factory=dict)
    vehicle_history: dict[str, list[tuple[int | None, dict[str, Any]]]] = field(default_factory=dict)
    """Every registry row of each vehicle with the time it was loaded (``None`` = the file-start snapshot)."""

    def vehicle_at(self, vehicle_id: str, t_ns: int | None) -> dict[str, Any]:
        """The vehicle's registry row in force at ``t_ns`` (the first one known if none was loaded by then)."""
        rows = self.vehicle_history.get(vehicle_id)
        if not rows:
            return self.vehicles.get(vehicle_id, {})
        best = rows[0][1]
        for at, row in rows:
            if at is None or (t_ns is not None and at <= t_ns):
                best = row
        return best


class _Columns:
    def __init__(self) -> None:
        self.recv: list[int] = []
        self.states: list[VehicleState] = []

    def add(self, recv_ns: int, states: Sequence[VehicleState]) -> None:
        for s in states:
            self.recv.append(recv_ns)
            self.states.append(s)


def _tracks(cols: _Columns, info: RecordingInfo) -> dict[str, Track]:
    if not cols.states:
        return {}
    if info.frame is None:
        raise DomainError("file", "the recording has no ENU origin in its metadata; positions cannot be compared")
    st = cols.states
    lat = np.fromiter((s.lat for s in st), float, len(st))
    lon = np.fromiter((s.lon for s in st), float, len(st))
    alt = np.fromiter((s.alt for s in st), float, len(st))
    v_local = np.array([(s.v_east, s.v_north, s.v_up) for s in st], dtype=float)
    pos = info.frame.to_enu(lat, lon, alt)
    vel = info.frame.velocity_to_enu(lat, lon, v_local)
    recv = np.asarray(cols.recv, dtype=np.int64)
    send = np.fromiter((s.send_time_ns for s in st), np.int64, len(st))
    seq = np.fromiter((s.seq for s in st), np.int64, len(st))
    rows: dict[str, list[int]] = defaultdict(list)
    for i, s in enumerate(st):
        rows[s.vehicle_id].append(i)
    out = {}
    for vid, idx_list in rows.items():
        idx = np.asarray(idx_list)
        idx = idx[np.argsort(recv[idx], kind="stable")]
        out[vid] = Track(recv[idx], send[idx], seq[idx], pos[idx], vel[idx])
    return out


def _certificate_from(d: Mapping[str, Any], at_ns: int | None) -> Certificate | None:
    """A certificate from a registry snapshot row (registry, monitor or event layout), ``None`` if unusable."""
    cid = d.get("certificate_id", d.get("id"))
    own, obs, r_s = d.get("ownship_id"), d.get("obstacle_id"), d.get("r_s")
    if not (isinstance(cid, str) and isinstance(own, str) and isinstance(obs, str) and isinstance(r_s, int | float)):
        return None
    inputs = dict(d.get("inputs") or {})
    for name in ("l", "r_m", "r_o", "T_s", "tau_dm", "theta_m", "b", "b_o", "v_m", "v_bo", "v_o", "n_max"):
        if name in d and name not in inputs:
            inputs[name] = d[name]
    threshold = d.get("r_s_plus_r_o")
    if not isinstance(threshold, int | float):
        r_o = inputs.get("r_o")
        threshold = float(r_s) + float(r_o) if isinstance(r_o, int | float) else float(r_s)
    return Certificate(cid, own, obs, float(r_s), float(threshold), inputs, at_ns)


def collect(files: Sequence[Path]) -> Evidence:
    """Read ``files`` (one recording, possibly rotated) into :class:`Evidence`."""
    info = read_info(files)
    states, truth = _Columns(), _Columns()
    alerts: list[tuple[int, Alert]] = []
    links: dict[str, list[LinkReport]] = defaultdict(list)
    certs: dict[str, Certificate] = {}
    rejections: Counter[str] = Counter()
    undecodable: Counter[str] = Counter()
    heartbeats: list[RecorderStatus] = []
    vehicles: dict[str, dict[str, Any]] = {}
    history: dict[str, list[tuple[int | None, dict[str, Any]]]] = defaultdict(list)
    for snap in info.registry[:1]:
        for row in snap.get("certificates", []) if isinstance(snap.get("certificates"), list) else []:
            cert = _certificate_from(row, None) if isinstance(row, Mapping) else None
            if cert is not None:
                certs[cert.certificate_id] = cert
        for row in snap.get("vehicles", []) if isinstance(snap.get("vehicles"), list) else []:
            if isinstance(row, Mapping):
                vid = row.get("vehicle_id", row.get("id"))
                if isinstance(vid, str):
                    vehicles[vid] = dict(row)
                    history[vid].append((None, dict(row)))
    for rec in iter_recording(files):
        kind = rec.kind
        try:
            if kind == "state":
                states.add(rec.log_time_ns, [decode_state(rec.data)])
            elif kind == "batch":
                states.add(rec.log_time_ns, decode_batch(rec.data).states)
            elif kind == "truth":
                truth.add(rec.log_time_ns, [decode_state(rec.data)])
            elif kind == "alerts":
                alerts.append((rec.log_time_ns, decode(rec.data, Alert)))
            elif kind == "links":
                report = decode(rec.data, LinkReport)
                links[report.vehicle_id].append(report)
            elif kind == "audit/rejections":
                rejections[decode(rec.data, Rejection).reason_kind] += 1
            elif kind == "audit/recorder":
                heartbeats.append(msgspec.json.decode(rec.data, type=RecorderStatus))
            elif kind == "audit/certificates":
                _apply_event(certs, msgspec.json.decode(rec.data, type=CertificateEvent))
            elif kind == "audit/registry":
                _apply_load(certs, vehicles, history, msgspec.json.decode(rec.data, type=RegistryLoad))
        except (WireDecodeError, msgspec.ValidationError, msgspec.DecodeError):
            undecodable[kind or "raw"] += 1  # recorded as it arrived; the monitor rejected it too
    return Evidence(
        info=info,
        tracks=_tracks(states, info),
        truth=_tracks(truth, info),
        alerts=alerts,
        link_reports=dict(links),
        certificates=certs,
        rejections=rejections,
        undecodable=undecodable,
        heartbeats=heartbeats,
        vehicles=vehicles,
        vehicle_history=dict(history),
    )


def _apply_event(certs: dict[str, Certificate], ev: CertificateEvent) -> None:
    if ev.event == "issued":
        inputs = dict(ev.inputs)
        if ev.r_m is not None:
            inputs.setdefault("r_m", ev.r_m)
        if ev.r_o is not None:
            inputs.setdefault("r_o", ev.r_o)
        certs[ev.certificate_id] = Certificate(
            ev.certificate_id, ev.ownship_id, ev.obstacle_id, ev.r_s, ev.r_s_plus_r_o, inputs, ev.at_ns
        )
        if ev.expires_at_ns is not None:
            certs[ev.certificate_id].in_force_until_ns = ev.expires_at_ns
            certs[ev.certificate_id].ended_by = "expiry"
        return
    cert = certs.get(ev.certificate_id)
    if cert is None:  # superseded/revoked before this recording began: known only by this event
        cert = Certificate(
            ev.certificate_id, ev.ownship_id, ev.obstacle_id, ev.r_s, ev.r_s_plus_r_o, dict(ev.inputs), None
        )
        certs[ev.certificate_id] = cert
    cert.in_force_until_ns = ev.at_ns
    cert.ended_by = ev.event


def _apply_load(
    certs: dict[str, Certificate],
    vehicles: dict[str, dict[str, Any]],
    history: dict[str, list[tuple[int | None, dict[str, Any]]]],
    load: RegistryLoad,
) -> None:
    """A registry snapshot the monitor loaded: new certificates start, vanished ones end, at ``load.now_ns``."""
    for row in load.snapshot.get("vehicles", []):
        if isinstance(row, Mapping) and isinstance(row.get("vehicle_id"), str):
            vehicles[row["vehicle_id"]] = dict(row)
            history[row["vehicle_id"]].append((load.now_ns, dict(row)))
    seen = set()
    for row in load.snapshot.get("certificates", []):
        cert = _certificate_from(row, load.now_ns) if isinstance(row, Mapping) else None
        if cert is None:
            continue
        seen.add(cert.certificate_id)
        old = certs.get(cert.certificate_id)
        if old is None or (
            old.ended_by != "expiry" and old.in_force_until_ns is not None and old.in_force_until_ns <= load.now_ns
        ):
            certs[cert.certificate_id] = cert  # new, or back in force after it had ended
    for cert in certs.values():
        if cert.certificate_id not in seen and cert.in_force_until_ns is None and cert.ended_by == "":
            cert.in_force_until_ns = load.now_ns
            cert.ended_by = "no longer in force in the registry"
