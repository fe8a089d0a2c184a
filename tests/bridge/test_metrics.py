"""The bridges' Prometheus metrics (``utm_bridge_*``), scraped over real HTTP on loopback.

The live tests run ``utm bridge adsb --source`` and ``utm bridge mavlink udpin:`` in their own
processes with ``--metrics-port 0``, feed them real frames mixed with bad ones, scrape
``/metrics`` while they run and parse it with prometheus-client's own parser.  The ADS-B
figures must equal, reason by reason, what the same lines give through the bridge's pure
decoder in this process.
"""

from __future__ import annotations

import json
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
import zenoh

from tests.bridge import mavlink_frames as mf
from tests.scrape import metrics_process, sample, samples, scrape_until, types
from tests.transport.loopback import free_port
from utm.bridge.metrics import serve_bridge_metrics
from utm.bridge.publish import INVALID_ID, INVALID_STATE, StatePublisher
from utm.transport.bus import InMemoryBus
from utm.wire import VehicleState

ROOT = Path(__file__).resolve().parents[2]
UTM = str(Path(sys.executable).parent / "utm")


def _state(vid: str, alt: float = 500.0) -> VehicleState:
    return VehicleState(vid, 0, 1, 47.0, 8.0, alt, 0.0, 0.0, 0.0)


def test_publisher_counts_are_served_and_follow_the_bridge() -> None:
    with (
        StatePublisher(InMemoryBus(), airspace="zrh", operator_id="op1") as pub,
        serve_bridge_metrics(pub, "test", 0) as endpoint,
    ):
        assert endpoint is not None and endpoint.host == "127.0.0.1" and endpoint.port > 0
        first = httpx.get(endpoint.url, timeout=5).text
        assert sample(first, "utm_bridge_published_total", bridge="test") == 0
        # the publisher's own reasons exist before they happen, so rate() has a start
        assert sample(first, "utm_bridge_dropped_total", bridge="test", reason=INVALID_STATE) == 0
        assert sample(first, "utm_bridge_dropped_total", bridge="test", reason=INVALID_ID) == 0
        pub.publish(_state("a"))
        pub.publish(_state("b"), assign_seq=True)
        pub.publish(_state("c", alt=float("nan")))
        pub.publish(_state("no/slash"))
        pub.drop("crc", 3)
        pub.count("messages", 9)
        text = httpx.get(endpoint.url, timeout=5).text
        port = endpoint.port
    assert sample(text, "utm_bridge_published_total", bridge="test") == 2
    assert sample(text, "utm_bridge_puts_total", bridge="test") == 2
    assert sample(text, "utm_bridge_vehicles", bridge="test") == 2
    assert sample(text, "utm_bridge_dropped_total", bridge="test", reason="crc") == 3
    assert sample(text, "utm_bridge_dropped_total", bridge="test", reason=INVALID_STATE) == 1
    assert sample(text, "utm_bridge_dropped_total", bridge="test", reason=INVALID_ID) == 1
    assert sample(text, "utm_bridge_counted_total", bridge="test", what="messages") == 9
    kinds = types(text)
    assert kinds["utm_bridge_dropped"] == "counter" and kinds["utm_bridge_vehicles"] == "gauge"
    assert (sample(text, "process_resident_memory_bytes") or 0) > 0
    with pytest.raises(httpx.TransportError):  # the server is gone with the block
        httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=2)


def test_without_a_port_nothing_is_served_and_a_busy_port_is_refused() -> None:
    pub = StatePublisher(InMemoryBus(), airspace="zrh", operator_id="op1")
    with serve_bridge_metrics(pub, "test", None) as endpoint:
        assert endpoint is None
    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = int(busy.getsockname()[1])
        with pytest.raises(OSError), serve_bridge_metrics(pub, "test", port):
            pass


# -- the real commands ---------------------------------------------------------------------------


def _zenoh_listener(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    return conf


def _adsb_lines() -> list[str]:
    """30 s of the real CDG climb-out as time-stamped AVR lines, with bad lines between good ones."""
    from tests.bridge import real_flight

    good = real_flight.avr_lines(real_flight.window(30.0))
    out: list[str] = []
    for k, line in enumerate(good):
        out.append(line)
        if k % 10 == 0:  # a DF 17 frame with one hex digit changed: fails its CRC
            t, frame = line.split(" ", 1)
            bad = frame[:9] + ("0" if frame[9] != "0" else "1") + frame[10:]
            out.append(f"{t} {bad}")
        if k % 25 == 0:
            out.append("this is not a frame")
    return out


def _scraped(text: str, bridge: str) -> tuple[float | None, dict[str, float], dict[str, float]]:
    """Published, non-zero drops by reason, and other counts, as scraped."""
    got = samples(text)
    drops = {dict(lb)["reason"]: v for (n, lb), v in got.items() if n == "utm_bridge_dropped_total" and v}
    counted = {dict(lb)["what"]: v for (n, lb), v in got.items() if n == "utm_bridge_counted_total"}
    return sample(text, "utm_bridge_published_total", bridge=bridge), drops, counted


def _expected_adsb(lines: list[str]) -> tuple[int, dict[str, int], dict[str, int]]:
    from utm.bridge.adsb import AdsbBridge

    pub = StatePublisher(InMemoryBus(), airspace="met", operator_id="adsb")
    bridge = AdsbBridge(pub)
    for line in lines:
        bridge.feed_line(line)
    s = pub.summary()
    return s.published, s.dropped, s.counters


@pytest.mark.integration
def test_adsb_live_source_drops_by_reason_are_scraped() -> None:
    lines = _adsb_lines()
    published, dropped, counters = _expected_adsb(lines)
    # what the live source must show; "lines" is counted by the line reader of recordings only
    expected = (published, dropped, {k: v for k, v in counters.items() if k != "lines"})
    assert published > 30 and dropped.get("crc", 0) > 10 and dropped.get("malformed_line", 0) > 2
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(30.0)
    release = threading.Event()

    def serve() -> None:  # a dump1090-like AVR port: all lines, then open until released
        with srv:
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                return
            with conn:
                conn.sendall("".join(f"{x}\n" for x in lines).encode())
                release.wait(60)

    threading.Thread(target=serve, daemon=True).start()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(_zenoh_listener(endpoint)) as session:
        received = []
        sub = session.declare_subscriber("utm/v2/met/**", lambda s: received.append(str(s.key_expr)))
        cmd = [UTM, "bridge", "adsb", "--source", f"127.0.0.1:{srv.getsockname()[1]}", "--airspace", "met"]
        cmd += ["--connect", endpoint, "--dev", "--metrics-port", "0"]
        with metrics_process(cmd) as (proc, url, err):
            text = scrape_until(url, lambda t: _scraped(t, "adsb") == expected)
            release.set()  # the source closes: the bridge prints its summary and ends
            proc.wait(timeout=30)
        sub.undeclare()
    assert proc.returncode == 0, "".join(err)
    assert _scraped(text, "adsb") == expected, "".join(err)
    summary = "".join(err)
    assert f"published {published} states" in summary
    assert f"crc={dropped['crc']}" in summary
    assert len(received) == published  # every state counted as published reached the subscriber


@pytest.mark.integration
def test_mavlink_udp_bad_datagrams_are_scraped_and_match_the_summary() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    udp_port = free_port(socket.SOCK_DGRAM)
    enc = mf.encoder(sysid=7)
    rounds = 20
    with (
        zenoh.open(_zenoh_listener(endpoint)) as _session,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp,
    ):
        cmd = [UTM, "bridge", "mavlink", f"udpin:127.0.0.1:{udp_port}", "--operator", "op-met"]
        cmd += ["--airspace", "met", "--connect", endpoint, "--dev", "--for", "60", "--metrics-port", "0"]
        with metrics_process(cmd) as (proc, url, err):
            boot_ns = time.time_ns() - 1_000_000_000
            sent, text, published = 0, "", 0.0
            # One round at a time, each waited for until its state is published (UDP may lose one:
            # then the next round goes). The last round's state comes after its bad datagrams,
            # so when it is counted, everything sent has been read.
            while published < rounds and sent < 3 * rounds:
                now_ns = time.time_ns()
                t = now_ns // 1000
                udp.sendto(bytes(mf.system_time(t, (now_ns - boot_ns) // 1_000_000).pack(enc)), ("127.0.0.1", udp_port))
                udp.sendto(bytes(mf.gps(t).pack(enc)), ("127.0.0.1", udp_port))
                udp.sendto(bytes(range(256)) * 2, ("127.0.0.1", udp_port))
                udp.sendto(bytes(mf.gpi((time.time_ns() - boot_ns) // 1_000_000).pack(enc)), ("127.0.0.1", udp_port))
                sent += 1
                before = published
                text = scrape_until(
                    url,
                    lambda t: (sample(t, "utm_bridge_published_total", bridge="mavlink") or 0) > before,  # noqa: B023
                    timeout_s=5.0,
                )
                published = sample(text, "utm_bridge_published_total", bridge="mavlink") or 0.0
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
    summary = "".join(err)
    assert proc.returncode == 0, summary
    bad = sample(text, "utm_bridge_dropped_total", bridge="mavlink", reason="bad_data")
    assert rounds == published <= sent, summary
    assert bad is not None and bad > 0, text
    # nothing was sent after the last scrape: the summary printed at Ctrl-C says the same
    assert f"published {int(published)} states" in summary, summary
    assert f"bad_data={int(bad)}" in summary, summary


def test_every_bridge_command_takes_the_metrics_options() -> None:
    import typer.main

    from utm.cli.bridge import app

    group = typer.main.get_command(app)
    commands = group.commands  # type: ignore[attr-defined]
    assert {"adsb", "mavlink"} <= set(commands)
    for name, command in commands.items():
        options = {p.name for p in command.params}
        assert {"metrics_port", "metrics_host"} <= options, f"utm bridge {name} has no --metrics-port"
