"""Wire message types (version ``v1``) of the ``utm/v2`` key space, as msgspec Structs.

These are the *wire* models (STYLE.md point 4): what fleets, the simulator
and the monitor put on Zenoh, what the recorder stores, and what
``schemas/*.schema.json`` is generated from.  Database tables and API models
are separate types; convert at the boundary.

Conventions (DESIGN.md §3):

- SI units: metres, seconds, m/s.  Times are integer nanoseconds since the
  Unix epoch (UTC), in fields ending ``_ns``; durations in seconds end ``_s``.
- Positions are WGS84 latitude/longitude (degrees) and altitude above the
  ellipsoid (m), as in ASTM F3411 ``RIDAircraftPosition``; velocity is
  east/north/up (m/s) in the local level frame at the vehicle.
- Every float carries finite bounds (``msgspec.Meta``), so NaN, infinity and
  absurd magnitudes are refused by every decoder and by the JSON Schema.
- Every type is closed (``forbid_unknown_fields``): a misspelt optional field
  is an error, not a silently missing value.  Additions go to a new message
  version (and a new version of the key space), never silently into ``v1``.
  The key space is at ``utm/v2`` (the operator chunk, :mod:`utm.wire.keys`);
  the messages did not change with it and are still ``v1``.  One exception,
  not versioned (issue 14): ``Alert.uncertainty_policy`` (optional, null by
  default) and the assumption ``accuracy``; an older v1 reader refuses alerts
  carrying them, so the monitor and its alert readers upgrade together
  (docs/wire.md).

Struct construction does not validate (msgspec's design); values are checked
when decoded, and :func:`utm.wire.codec.encode` checks by default.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

__all__ = [
    "ALERT_KINDS",
    "ASSUMPTIONS",
    "ID_PATTERN",
    "Alert",
    "AlertKind",
    "Assumption",
    "HorizontalAccuracy",
    "LinkReport",
    "Rejection",
    "SpeedAccuracy",
    "StateBatch",
    "VehicleState",
    "VerticalAccuracy",
]

ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}(?!\n)$"
"""Identifiers (vehicle, fleet, alert): 1-64 characters, safe as one key-expression chunk.

Starts with a letter or digit (so never ``@``-verbatim, ``*`` or ``$*``), then
letters, digits, ``.``, ``_``, ``-``; no ``/``, ``*``, ``$``, ``?``, ``#``.
Covers ANSI/CTA-2063-A serial numbers and UUIDs.  The ``(?!\n)`` is there
because Python's ``$`` (used by msgspec and by the ``jsonschema`` package)
also matches before a final newline; ECMA-262's does not, so the pattern
means the same in both.
"""

_INT64_MAX = 2**63 - 1

# Bounds only; each field says what it is.  Finite bounds on every float refuse NaN/inf.
Ident = Annotated[str, msgspec.Meta(pattern=ID_PATTERN)]
TimeNs = Annotated[int, msgspec.Meta(ge=0, le=_INT64_MAX)]
Seq = Annotated[int, msgspec.Meta(ge=0, le=_INT64_MAX)]
Latitude = Annotated[float, msgspec.Meta(ge=-90.0, le=90.0)]
Longitude = Annotated[float, msgspec.Meta(ge=-180.0, le=180.0)]
Altitude = Annotated[float, msgspec.Meta(ge=-500.0, le=100_000.0)]
Velocity = Annotated[float, msgspec.Meta(ge=-1000.0, le=1000.0)]  # plausibility, wider than F3411's 254 m/s
Distance = Annotated[float, msgspec.Meta(ge=0.0, le=1e9)]
Age = Annotated[float, msgspec.Meta(ge=-1e6, le=1e9)]  # < 0 only when clocks are offset
Duration = Annotated[float, msgspec.Meta(ge=0.0, le=1e9)]
SignedDuration = Annotated[float, msgspec.Meta(ge=-1e6, le=1e9)]  # receive - send can be < 0 with clock offset
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Bounded = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
Count = Annotated[int, msgspec.Meta(ge=0, le=_INT64_MAX)]
Text = Annotated[str, msgspec.Meta(max_length=4096)]

# ASTM F3411-22a enumerations (uas_standards.astm.f3411.v22a.api), same spelling.
HorizontalAccuracy = Literal[
    "HAUnknown",
    "HA10NMPlus",
    "HA10NM",
    "HA4NM",
    "HA2NM",
    "HA1NM",
    "HA05NM",
    "HA03NM",
    "HA01NM",
    "HA005NM",
    "HA30m",
    "HA10m",
    "HA3m",
    "HA1m",
]
VerticalAccuracy = Literal["VAUnknown", "VA150mPlus", "VA150m", "VA45m", "VA25m", "VA10m", "VA3m", "VA1m"]
SpeedAccuracy = Literal["SAUnknown", "SA10mpsPlus", "SA10mps", "SA3mps", "SA1mps", "SA03mps"]


def _d(text: str) -> msgspec.Meta:
    return msgspec.Meta(description=text)


class VehicleState(msgspec.Struct, frozen=True, forbid_unknown_fields=True, omit_defaults=True, gc=False):
    """One position broadcast of one vehicle (key ``utm/v2/<airspace>/state/<operator>/<vehicle_id>``).

    ``seq`` grows by one per send, so a receiver measures loss from gaps;
    ``send_time_ns`` (UTC) lets it measure delay as receive minus send time,
    which assumes synchronised clocks (docs/wire.md).  Accuracy categories
    are F3411's 95 % categories; absent means not reported.
    """

    vehicle_id: Annotated[Ident, _d("Broadcasting vehicle; equals the last chunk of the state key.")]
    seq: Annotated[Seq, _d("Sequence number, +1 per broadcast of this vehicle (gaps = losses).")]
    send_time_ns: Annotated[TimeNs, _d("Time the estimate was sent, ns since the Unix epoch (UTC).")]
    lat: Annotated[Latitude, _d("WGS84 latitude of the estimated position (deg).")]
    lon: Annotated[Longitude, _d("WGS84 longitude of the estimated position (deg).")]
    alt: Annotated[Altitude, _d("Altitude above the WGS84 ellipsoid (m); F3411's -1000 'unknown' is refused.")]
    v_east: Annotated[Velocity, _d("Velocity east in the level frame at the vehicle (m/s).")]
    v_north: Annotated[Velocity, _d("Velocity north in the level frame at the vehicle (m/s).")]
    v_up: Annotated[Velocity, _d("Velocity up in the level frame at the vehicle (m/s).")]
    accuracy_h: Annotated[HorizontalAccuracy | None, _d("F3411 horizontal accuracy category (95 %).")] = None
    accuracy_v: Annotated[VerticalAccuracy | None, _d("F3411 vertical accuracy category (95 %).")] = None
    speed_accuracy: Annotated[SpeedAccuracy | None, _d("F3411 speed accuracy category (95 %).")] = None


class StateBatch(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Many broadcasts in one sample, for a fleet gateway (key ``utm/v2/<airspace>/batch/<operator>/<fleet>``).

    Each state keeps its own ``seq`` and ``send_time_ns``; a batch is
    transport, not a new clock.  Usually one sample per vehicle per tick.
    """

    fleet: Annotated[Ident, _d("Fleet gateway; equals the last chunk of the batch key.")]
    states: Annotated[list[VehicleState], msgspec.Meta(max_length=1_000_000), _d("The relayed broadcasts.")]


AlertKind = Literal["advisory", "violation", "clear", "uncertified", "assumption_violated"]
ALERT_KINDS: tuple[str, ...] = AlertKind.__args__  # type: ignore[attr-defined]

Assumption = Literal["loss", "delay", "stale", "accuracy"]
ASSUMPTIONS: tuple[str, ...] = Assumption.__args__  # type: ignore[attr-defined]


class Alert(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A monitor decision about the directed pair ownship <- obstacle (key ``.../alerts/<ownship>/<obstacle>``).

    Kinds: ``advisory`` (``||e_o||`` within the margin above ``radius``),
    ``violation`` (``||e_o|| < radius``; under the monitor's default
    held-age threshold, Theorem A' of ``docs/formula2.md``, ``radius`` is
    ``S + b + b_o + v_m a_own + v_o a_o`` and a violation means the held data
    no longer prove the pair apart; under the fixed threshold it is
    ``r_s + r_o`` and the certificate's guarantee no longer holds), ``clear`` (a previous advisory/violation
    ended), ``uncertified`` (proximity without a valid certificate),
    ``assumption_violated`` (the link obstacle -> ownship breaks the
    certificate's ``theta_m``/``tau_dm``/staleness assumption; ``assumption``,
    ``measured`` and ``certified`` say which and by how much, in the
    assumption's unit: loss as a fraction, delay and staleness in s).

    ``obstacle_id`` is ``None`` only for an alert about the ownship alone
    (its key then uses the chunk ``_``, see :mod:`utm.wire.keys`).
    """

    alert_id: Annotated[Ident, _d("Unique id of this alert (an open conflict keeps its id until cleared).")]
    kind: Annotated[AlertKind, _d("advisory, violation, clear, uncertified or assumption_violated.")]
    ownship_id: Annotated[Ident, _d("Ownship i of the directed pair i <- j.")]
    obstacle_id: Annotated[Ident | None, _d("Obstacle j of the directed pair; null for an ownship-only alert.")]
    e_o_norm: Annotated[Distance | None, _d("||e_o|| = ||xi_hat_i - xi_hat_j|| with both built with l_i (m).")]
    radius: Annotated[
        Distance | None,
        _d(
            "Violation threshold judged against (m): by default the held-age threshold of Theorem A' "
            "(S + b + b_o + v_m a_own + v_o a_o, ages plus the evaluation period); r_s + r_o under the fixed threshold."
        ),
    ]
    r_s: Annotated[Distance | None, _d("Certified safety radius r_s(i <- j) (m).")]
    certificate_id: Annotated[
        Annotated[str, msgspec.Meta(max_length=128)] | None, _d("Certificate in force; null if none (uncertified).")
    ]
    ownship_data_age_s: Annotated[Age | None, _d("Age of the ownship estimate at eval_time_ns (s).")]
    obstacle_data_age_s: Annotated[Age | None, _d("Age of the obstacle estimate at eval_time_ns (s).")]
    eval_time_ns: Annotated[TimeNs, _d("Evaluation time, ns since the Unix epoch (UTC).")]
    detail: Annotated[Text, _d("Human-readable explanation.")] = ""
    assumption: Annotated[
        Assumption | None,
        _d(
            "For assumption_violated: loss, delay, stale, or accuracy (the obstacle now reports accuracy "
            "categories looser than the bounds its certificate took from them)."
        ),
    ] = None
    measured: Annotated[Bounded | None, _d("For assumption_violated: measured value (fraction or s).")] = None
    certified: Annotated[
        Bounded | None, _d("For assumption_violated: certified theta_m, tau_dm or limit (s); b_o (m) or v_bo (m/s).")
    ] = None
    uncertainty_policy: Annotated[
        Annotated[str, msgspec.Meta(max_length=100)] | None,
        _d(
            "The uncertainty policy (name@version, e.g. utm/containment-95@1.0.0) under which the certificate's "
            "noise bounds came from source accuracy figures (95 % containment, not hard bounds: docs/uncertainty.md); "
            "null when they were declared."
        ),
    ] = None


class LinkReport(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Measured link statistics of one broadcaster over a sliding window (key ``.../links/<vehicle_id>``).

    ``loss_rate`` is from sequence gaps; delays are receive minus send time
    (s) and ``None`` when no sample is in the window; ``stale`` is true when
    the track has been silent longer than the certified assumptions allow.
    """

    vehicle_id: Annotated[Ident, _d("Broadcaster whose link is measured.")]
    window_s: Annotated[Duration, _d("Length of the sliding window (s).")]
    samples: Annotated[Count, _d("Broadcasts received in the window.")]
    interval_mean_s: Annotated[Duration | None, _d("Mean interval between received broadcasts (s).")]
    loss_rate: Annotated[Fraction, _d("Fraction of sequence numbers missing in the window.")]
    delay_p50_s: Annotated[SignedDuration | None, _d("Median receive - send time (s).")]
    delay_p99_s: Annotated[SignedDuration | None, _d("99th percentile of receive - send time (s).")]
    delay_max_s: Annotated[SignedDuration | None, _d("Largest receive - send time (s).")]
    stale: Annotated[bool, _d("Silent longer than the certified assumptions allow.")]
    last_seq: Annotated[Seq | None, _d("Last sequence number received.")]
    measured_at_ns: Annotated[TimeNs, _d("Time of measurement, ns since the Unix epoch (UTC).")]


class Rejection(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One refused input, for the audit recorder: what arrived where, and why it was refused.

    ``reason_kind`` is one of :data:`utm.wire.codec.REASON_KINDS` or a
    monitor-level kind (e.g. ``unknown_vehicle``, ``replayed_seq``).
    """

    key: Annotated[str, msgspec.Meta(max_length=1024), _d("Key expression the payload arrived on.")]
    reason_kind: Annotated[
        str, msgspec.Meta(pattern=r"^[a-z][a-z0-9_]{0,63}(?!\n)$"), _d("Why: malformed, schema, non_finite, ...")
    ]
    detail: Annotated[Text, _d("The decoder's or the monitor's message.")]
    received_at_ns: Annotated[TimeNs, _d("Receive time, ns since the Unix epoch (UTC).")]
    payload_size: Annotated[Count, _d("Payload length (bytes).")]
