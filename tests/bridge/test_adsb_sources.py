"""The ADS-B bridge's other inputs on the real recordings of ``traffic``'s samples (MIT, read from the
installed package): Beast binary (dump1090), a readsb ``trace_full``, OpenSky state vectors (Rega over
Zurich), and SBS lines; each with garbage mixed in."""

from __future__ import annotations

import gzip
import json
import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from utm.bridge.adsb import AdsbBridge, RawFrame, StateVector
from utm.bridge.adsb_sources import (
    BeastFramer,
    line_events,
    opensky_rest_events,
    read_recording,
    readsb_trace_events,
    sbs_event,
    sniff_format,
    traffic_records_events,
)
from utm.bridge.publish import StatePublisher
from utm.bridge.samples import BEAST, READSB_TRACE, REGA_ZH, traffic_sample
from utm.transport.bus import InMemoryBus
from utm.wire import VehicleState, decode_state

FT, KT, FPM = 0.3048, 1852 / 3600, 0.3048 / 60


def _run(events: Any) -> tuple[list[VehicleState], StatePublisher]:
    bus = InMemoryBus()
    pub = StatePublisher(bus, airspace="test", operator_id="adsb")
    bridge = AdsbBridge(pub, clock=lambda: 0.0)
    sub = bus.subscribe("utm/v2/**")
    for ev in events:
        bridge.feed_event(ev)
    return [decode_state(r.payload) for r in sub.drain()], pub


def test_formats_are_sniffed() -> None:
    assert sniff_format(traffic_sample(BEAST)) == "beast"
    assert sniff_format(traffic_sample(READSB_TRACE)) == "readsb"
    assert sniff_format(traffic_sample(REGA_ZH)) == "opensky"


def test_beast_framing_matches_pymodes_and_every_frame_passes_crc_in_any_chunking() -> None:
    """The 239 frames of dump1090's Beast capture, framed here, are pyModeS's (its CLI's private parser, the
    oracle) in every chunking of the stream; every ADS-B frame among them passes pyModeS's CRC."""
    from pyModeS.cli._source import _parse_beast_buffer

    data = traffic_sample(BEAST).read_bytes()
    oracle, rest = _parse_beast_buffer(data)
    assert len(oracle) == 239 and rest == b""
    want = [(ticks, hexstr.upper()) for ticks, hexstr in oracle]
    for size in (1, 2, 7, 23, 64, 1000, len(data)):
        framer = BeastFramer()
        got = [(c, h) for i in range(0, len(data), size) for c, _sig, h in framer.feed(data[i : i + size])]
        assert got == want, size
        assert framer.garbage == 0
    _, pub = _run(read_recording(traffic_sample(BEAST), start=1.7e9))
    assert "crc" not in pub.dropped and "malformed_line" not in pub.dropped
    assert pub.summary().counters["messages"] == 239


@settings(max_examples=150, deadline=None)
@given(st.lists(st.binary(max_size=60), max_size=8), st.integers(0, 238))
def test_fuzz_beast_garbage_never_crashes_and_loses_no_good_frame_after_it(junk: list[bytes], cut: int) -> None:
    """Garbage (with stray 0x1a bytes) before good frames: never a crash, and the frames that follow it are
    all framed once the stream is back in sync (at most the one frame the garbage ran into is lost)."""
    from pyModeS.cli._source import _parse_beast_buffer

    data = traffic_sample(BEAST).read_bytes()
    good = [h.upper() for _t, h in _parse_beast_buffer(data)[0]]
    framer = BeastFramer()
    for j in junk:
        list(framer.feed(j))
    got = [h for _c, _s, h in framer.feed(data)]
    assert got[-len(good) + 1 :] == good[1:]
    assert len(got) <= len(good) + 1 + sum(len(j) for j in junk) // 9


def test_readsb_trace_states_carry_its_geometric_altitude() -> None:
    doc = json.loads(traffic_sample(READSB_TRACE).read_text())
    states, pub = _run(readsb_trace_events(doc))
    points = [p for p in doc["trace"] if p[10] is not None]
    assert len(states) >= 2000
    assert {s.vehicle_id for s in states} == {"icao-ac671b"}
    by_t = {round((doc["timestamp"] + p[0]) * 1e9): p for p in points}
    for s in states:
        p = by_t[s.send_time_ns]
        assert (s.lat, s.lon) == (p[1], p[2])
        assert math.isclose(s.alt, p[10] * FT)  # alt_geom, WGS84 per readsb: never the barometric p[3]
        if None not in (p[4], p[5]) and (p[7], p[11]) != (None, None):  # else the last full velocity (<= 10 s)
            assert math.isclose(math.hypot(s.v_east, s.v_north), p[4] * KT)
    assert [s.seq for s in states] == list(range(len(states)))
    # points on the ground have no geometric altitude: refused, not guessed
    assert pub.dropped["no_altitude"] == sum(1 for p in doc["trace"] if p[10] is None and p[3] in (None, "ground"))


def _rega_rows() -> list[dict[str, Any]]:
    with gzip.open(traffic_sample(REGA_ZH), "rt") as f:
        rows: list[dict[str, Any]] = json.load(f)
    return rows


def test_opensky_state_vectors_of_rega_over_zurich() -> None:
    """traffic's records (feet, knots, ms) and the same rows as an OpenSky REST answer (SI) give the same
    states: the Rega helicopter's flight over Zurich at its geometric altitude."""
    rows = _rega_rows()
    from_records, pub = _run(traffic_records_events(rows))
    assert len(from_records) == len(rows) == 339 and pub.dropped == {}
    for s, r in zip(from_records, rows, strict=True):
        assert s.vehicle_id == "icao-4b43ac"
        assert abs(s.send_time_ns - r["last_position"] * 1_000_000) < 1000  # ms, through float seconds
        assert math.isclose(s.alt, r["geoaltitude"] * FT) and (s.lat, s.lon) == (r["latitude"], r["longitude"])
        assert math.isclose(math.hypot(s.v_east, s.v_north), r["groundspeed"] * KT)
        assert math.isclose(s.v_up, r["vertical_rate"] * FPM)
    assert 47.36 < min(s.lat for s in from_records) < max(s.lat for s in from_records) < 47.41
    rest = {
        "time": rows[-1]["timestamp"] // 1000,
        "states": [
            [r["icao24"], r["callsign"], "Switzerland", r["last_position"] / 1000, r["timestamp"] / 1000,
             r["longitude"], r["latitude"], r["altitude"] * FT, r["onground"], r["groundspeed"] * KT, r["track"],
             r["vertical_rate"] * FPM, None, r["geoaltitude"] * FT, str(r["squawk"]), r["spi"], 0, 8]
            for r in rows
        ],
    }  # fmt: skip
    from_rest, _ = _run(opensky_rest_events(rest))
    assert len(from_rest) == len(from_records)
    for a, b in zip(from_rest, from_records, strict=True):
        assert abs(a.send_time_ns - b.send_time_ns) < 1000 and math.isclose(a.alt, b.alt)
        assert math.isclose(a.v_east, b.v_east, abs_tol=1e-9) and math.isclose(a.v_up, b.v_up, abs_tol=1e-9)


def test_opensky_bad_rows_are_counted_and_good_ones_kept() -> None:
    rows = _rega_rows()[:20]
    mixed: list[Any] = [*rows[:10], "x", {"icao24": 5}, {"icao24": "4b43ac"}, *rows[10:]]
    states, pub = _run(traffic_records_events(mixed))
    assert len(states) == 20 and pub.dropped["malformed_line"] == 3
    no_geo = [{**r, "geoaltitude": None} for r in rows]
    states, pub = _run(traffic_records_events(no_geo))
    assert states == [] and pub.dropped["altitude_baro_only"] == 20  # pressure altitude is not geometric


def _sbs(kind: int, icao: str, t: str, **f: object) -> str:
    cols = [""] * 22
    cols[:10] = ["MSG", str(kind), "1", "1", icao, "1", "2019/05/24", t, "2019/05/24", t]
    for i, key in ((11, "alt"), (12, "gs"), (13, "trk"), (14, "lat"), (15, "lon"), (16, "vr")):
        if key in f:
            cols[i] = str(f[key])
    return ",".join(cols)


def test_sbs_positions_are_pressure_altitude_and_refused_velocity_taken() -> None:
    """SBS (port 30003) gives Mode C altitude and no GNSS-minus-baro: its positions are refused, never
    published as geometric; its velocities and bad lines are counted."""
    lines = [
        _sbs(4, "4B43AC", "21:18:39.000", gs=99.3, trk=94.3, vr=768),
        _sbs(3, "4B43AC", "21:18:40.000", alt=1975, lat=47.36648, lon=8.50123),
        "MSG,3,garbage",
        _sbs(3, "4B43AC", "21:18:41.000", alt=2000, lat=91.0, lon=8.5),
    ]
    ev = sbs_event(lines[0])
    assert isinstance(ev, StateVector) and ev.t == 1558732719.0 and math.isclose(ev.ground_speed or 0, 99.3 * KT)
    states, pub = _run(line_events(lines))
    assert states == []
    assert pub.dropped == {"altitude_baro_only": 1, "malformed_line": 2}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.text(max_size=120), max_size=10), st.lists(st.none() | st.integers() | st.text(), max_size=20))
def test_fuzz_lines_and_json_never_crash_never_publish(lines: list[str], row: list[Any]) -> None:
    events = [
        *line_events(["MSG," + s for s in lines]),
        *line_events(lines),
        *opensky_rest_events({"states": [row]}),
        *readsb_trace_events({"icao": "4b43ac", "timestamp": 1.0, "trace": [row]}),
        *traffic_records_events([dict(enumerate(row))]),
    ]
    states, _ = _run(events)
    assert states == []
    assert all(e is None or isinstance(e, RawFrame | StateVector) for e in events)


def test_a_pressure_altitude_feed_is_refused_whole_not_published_as_geometric() -> None:
    """traffic's ``noisy/noisy_spoofing`` (OpenSky state vectors in pandas' column layout) has pressure altitude
    only: every position is refused ``altitude_baro_only``, none published (its spoofed jumps included)."""
    states, pub = _run(read_recording(traffic_sample("noisy/noisy_spoofing.json.gz"), start=0.0))
    assert states == []
    assert pub.dropped == {"altitude_baro_only": 8670}
    assert pub.summary().counters["messages"] == 8681


def test_the_command_refuses_options_that_do_not_fit_its_source_and_starts_nothing() -> None:
    from typer.testing import CliRunner

    from utm.cli import app

    runner = CliRunner()
    for args, says in [
        (["--source", "127.0.0.1:1", "--retime"], "are for a --recording"),
        (["--source", "127.0.0.1:1", "--from-s", "5"], "are for a --recording"),
        (["--source", "127.0.0.1:1", "--format", "readsb"], "one of auto, avr, beast, sbs"),
        (["--recording", str(traffic_sample(BEAST)), "--format", "avr"], "one of auto, lines, beast"),
        ([], "exactly one of --recording and --source"),
    ]:
        result = runner.invoke(app, ["bridge", "adsb", "--dev", *args])
        assert result.exit_code == 2, (args, result.output)
        assert says in result.output, (args, result.output)


def test_a_live_source_with_its_own_stamps_gives_the_link_meter_a_delay_and_one_without_does_not() -> None:
    """Time-stamped lines on a live port carry the receiver's stamp: the meter measures receive - stamp
    (basis ``source_time``); bare AVR/Beast are stamped by the bridge itself: no delay (``receive_time``)."""
    import time

    from tests.bridge import real_flight
    from utm.bridge.linkstats import LinkMeter

    frames = [r for r in real_flight.window(60.0) if r["df"] == "17"]
    t_now = time.time()
    shift = t_now - frames[-1]["timestamp"] - 0.25  # the last frame was stamped 0.25 s ago
    for stamped, basis in ((True, "source_time"), (False, "receive_time")):
        meter = LinkMeter(window_s=600.0)
        pub = StatePublisher(InMemoryBus(), airspace="test", operator_id="adsb", link_meter=meter)
        bridge = AdsbBridge(pub, live=True)
        for r in frames:
            t = r["timestamp"] + shift
            bridge.clock = lambda t=t: t  # the bridge's receive time, for the unstamped run
            bridge.feed(RawFrame(r["frame"].upper(), t if stamped else None))
        report = meter.report("icao-393322")
        assert report is not None and report.samples == pub.published > 20
        assert report.delay_basis == basis
        if stamped:
            assert report.delay_p50_s is not None and 0.25 < report.delay_p50_s < 120
        else:
            assert report.delay_p50_s is None
