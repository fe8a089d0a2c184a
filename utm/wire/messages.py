"""Wire message types of the ``utm/v1`` key space, as msgspec Structs.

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
  is an error, not a silently missing value.  Additions go to a new version
  of the key space (``utm/v2``), never silently into ``v1``.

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

ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"
"""Identifiers (vehicle, fleet, alert): 1-64 characters, safe as one key-expression chunk.

Starts with a letter or digit (so never ``@``-verbatim, ``*`` or ``$*``), then
letters, digits, ``.``, ``_``, ``-``; no ``/``, ``*``, ``$``, ``?``, ``#``.
Covers ANSI/CTA-2063-A serial numbers and UUIDs.
"""

_INT64_MAX = 2**63 - 1

Ident = Annotated[str, msgspec.Meta(pattern=ID_PATTERN, description="Identifier, safe as a key-expression chunk.")]
TimeNs = Annotated[int, msgspec.Meta(ge=0, le=_INT64_MAX, description="Nanoseconds since the Unix epoch (UTC), int64.")]
Seq = Annotated[int, msgspec.Meta(ge=0, le=_INT64_MAX, description="Per-broadcaster sequence number, +1 per send.")]
Latitude = Annotated[float, msgspec.Meta(ge=-90.0, le=90.0, description="WGS84 latitude (deg).")]
Longitude = Annotated[float, msgspec.Meta(ge=-180.0, le=180.0, description="WGS84 longitude (deg).")]
Altitude = Annotated[
    float,
    msgspec.Meta(
        ge=-500.0, le=100_000.0, description="Altitude above the WGS84 ellipsoid (m); F3411 -1000 (unknown) is refused."
    ),
]
Velocity = Annotated[
    float,
    msgspec.Meta(ge=-1000.0, le=1000.0, description="Velocity component (m/s); bound is plausibility, not F3411."),
]
Distance = Annotated[float, msgspec.Meta(ge=0.0, le=1e9, description="Distance (m).")]
Age = Annotated[float, msgspec.Meta(ge=-1e6, le=1e9, description="Data age at evaluation (s); < 0 means clock skew.")]
Duration = Annotated[float, msgspec.Meta(ge=0.0, le=1e9, description="Duration (s).")]
SignedDuration = Annotated[
    float, msgspec.Meta(ge=-1e6, le=1e9, description="Duration (s); may be < 0 when clocks are offset.")
]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0, description="Fraction in [0, 1].")]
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


class VehicleState(msgspec.Struct, frozen=True, forbid_unknown_fields=True, omit_defaults=True, gc=False):
    """One position broadcast of one vehicle (key ``utm/v1/<airspace>/state/<vehicle_id>``).

    ``seq`` grows by one per send, so a receiver measures loss from gaps;
    ``send_time_ns`` (UTC) lets it measure delay as receive minus send time,
    which assumes synchronised clocks (docs/wire.md).  Accuracy categories
    are F3411's 95 % categories; ``None`` means not reported.
    """

    vehicle_id: Ident
    seq: Seq
    send_time_ns: TimeNs
    lat: Latitude
    lon: Longitude
    alt: Altitude
    v_east: Velocity
    v_north: Velocity
    v_up: Velocity
    accuracy_h: HorizontalAccuracy | None = None
    accuracy_v: VerticalAccuracy | None = None
    speed_accuracy: SpeedAccuracy | None = None


class StateBatch(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Many broadcasts in one sample, for a fleet gateway (key ``utm/v1/<airspace>/batch/<fleet>``).

    Each state keeps its own ``seq`` and ``send_time_ns``; a batch is
    transport, not a new clock.  Usually one sample per vehicle per tick.
    """

    fleet: Ident
    states: Annotated[list[VehicleState], msgspec.Meta(max_length=1_000_000)]


AlertKind = Literal["advisory", "violation", "clear", "uncertified", "assumption_violated"]
ALERT_KINDS: tuple[str, ...] = AlertKind.__args__  # type: ignore[attr-defined]

Assumption = Literal["loss", "delay", "stale"]
ASSUMPTIONS: tuple[str, ...] = Assumption.__args__  # type: ignore[attr-defined]


class Alert(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A monitor decision about the directed pair ownship <- obstacle (key ``.../alerts/<ownship>/<obstacle>``).

    Kinds: ``advisory`` (``||e_o||`` within the margin above ``radius``),
    ``violation`` (``||e_o|| < radius = r_s + r_o``: the certificate's
    guarantee no longer holds), ``clear`` (a previous advisory/violation
    ended), ``uncertified`` (proximity without a valid certificate),
    ``assumption_violated`` (the link obstacle -> ownship breaks the
    certificate's ``theta_m``/``tau_dm``/staleness assumption; ``assumption``,
    ``measured`` and ``certified`` say which and by how much, in the
    assumption's unit: loss as a fraction, delay and staleness in s).

    ``obstacle_id`` is ``None`` only for an alert about the ownship alone
    (its key then uses the chunk ``_``, see :mod:`utm.wire.keys`).
    """

    alert_id: Ident
    kind: AlertKind
    ownship_id: Ident
    obstacle_id: Ident | None
    e_o_norm: Distance | None
    radius: Distance | None
    r_s: Distance | None
    certificate_id: Annotated[str, msgspec.Meta(max_length=128)] | None
    ownship_data_age_s: Age | None
    obstacle_data_age_s: Age | None
    eval_time_ns: TimeNs
    detail: Text = ""
    assumption: Assumption | None = None
    measured: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)] | None = None
    certified: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)] | None = None


class LinkReport(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Measured link statistics of one broadcaster over a sliding window (key ``.../links/<vehicle_id>``).

    ``loss_rate`` is from sequence gaps; delays are receive minus send time
    (s) and ``None`` when no sample is in the window; ``stale`` is true when
    the track has been silent longer than the certified assumptions allow.
    """

    vehicle_id: Ident
    window_s: Duration
    samples: Count
    interval_mean_s: Duration | None
    loss_rate: Fraction
    delay_p50_s: SignedDuration | None
    delay_p99_s: SignedDuration | None
    delay_max_s: SignedDuration | None
    stale: bool
    last_seq: Seq | None
    measured_at_ns: TimeNs


class Rejection(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One refused input, for the audit recorder: what arrived where, and why it was refused.

    ``reason_kind`` is one of :data:`utm.wire.codec.REASON_KINDS` or a
    monitor-level kind (e.g. ``unknown_vehicle``, ``replayed_seq``).
    """

    key: Annotated[str, msgspec.Meta(max_length=1024)]
    reason_kind: Annotated[str, msgspec.Meta(pattern=r"^[a-z][a-z0-9_]{0,63}$")]
    detail: Text
    received_at_ns: TimeNs
    payload_size: Count
