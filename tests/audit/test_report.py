"""The audit report on a recording whose answers are known in closed form."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from tests.audit.conftest import AIRSPACE, FRAME, T0, alert
from utm.audit import FileInfo, LogFile
from utm.audit.records import CertificateEvent
from utm.audit.render import render_html, render_json, render_text
from utm.audit.report import report_files
from utm.errors import DomainError
from utm.wire import VehicleState, encode, keys

L_OWN = 2.0
DELAY_NS = 20_000_000


def _states(vid: str, enu: np.ndarray, vel: tuple[float, float, float], t_ns: np.ndarray) -> list[VehicleState]:
    lat, lon, alt = FRAME.to_geodetic(enu)
    return [
        VehicleState(vid, i, int(t), float(la), float(lo), float(al), *vel)
        for i, (t, la, lo, al) in enumerate(zip(t_ns, lat, lon, alt, strict=True))
    ]


def _write_scenario(
    path: Path,
    delay_ns: int = DELAY_NS,
    metadata: dict[str, dict[str, str]] | None = None,
    n_max: int | None = None,
) -> None:
    """a flies east at 5 m/s past b, which hovers 4 m north of a's track; b loses every 5th packet.

    ``n_max`` makes the certificate a formula 2 one (its loss-run bound in the inputs, as the registry stores it).
    """
    t = np.arange(0, 121) * 100_000_000 + T0  # 12 s at 10 Hz
    x_a = -30.0 + 5.0 * (t - T0) / 1e9
    a = _states("a", np.column_stack([x_a, np.zeros_like(x_a), np.full_like(x_a, 20.0)]), (5.0, 0.0, 0.0), t)
    b = _states("b", np.tile([0.0, 4.0, 20.0], (t.size, 1)), (0.0, 0.0, 0.0), t)
    buf = io.BytesIO()
    log = LogFile(buf, FileInfo(airspace=AIRSPACE, started_at_ns=T0, frame=FRAME), chunk_size=8192, metadata=metadata)
    inputs: dict[str, float] = {"l": L_OWN, "r_m": 1.0, "r_o": 1.0, "T_s": 0.1, "theta_m": 0.1, "tau_dm": 0.05}
    if n_max is not None:
        inputs["n_max"] = n_max
    log.write_certificate(
        CertificateEvent("issued", "cert-1", "a", "b", 5.0, 6.0, T0, r_m=1.0, r_o=1.0, inputs=inputs), T0
    )
    alerts = {40: ("advisory", 8.0), 50: ("violation", 5.5), 75: ("clear", 9.0)}
    for i in range(t.size):
        for s in (a[i], b[i]):
            log.write(keys.truth_key(AIRSPACE, "op", s.vehicle_id), encode(s), s.send_time_ns, s.send_time_ns)
            if s.vehicle_id == "b" and i % 5 == 4:
                continue  # lost
            log.write(
                keys.state_key(AIRSPACE, "op", s.vehicle_id), encode(s), s.send_time_ns + delay_ns, s.send_time_ns
            )
        if i in alerts:
            kind, e_o = alerts[i]
            at = int(t[i]) + DELAY_NS
            log.write(keys.alert_key(AIRSPACE, "op", "a", "b"), encode(alert(kind, at, e_o, 6.0)), at, at)
    log.finish()
    path.write_bytes(buf.getvalue())


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    path = tmp_path / "scenario.mcap"
    _write_scenario(path)
    return path


def test_pair_numbers_match_the_closed_form(recording: Path) -> None:
    r = report_files([recording])
    [p] = [p for p in r.pairs if (p.ownship_id, p.obstacle_id) == ("a", "b")]
    # xi_a - xi_b = (x_a + 5 / l, -4, 0): smallest |.| = 4 when x_a = -2.5 (t = 5.5 s, a sample)
    assert p.min_e_o == pytest.approx(4.0, abs=1e-3)
    assert p.min_e_o_at_ns == T0 + 55 * 100_000_000  # on board: at the ownship's send time
    assert p.r_s_plus_r_o == 6.0 and p.e_o_below_radius is True
    # truth: |p_a - p_b| = 4 at x_a = 0 (t = 6 s); r_m + r_o = 2: no collision
    assert p.min_true_distance == pytest.approx(4.0, abs=1e-3)
    assert p.min_true_distance_at_ns == T0 + 60 * 100_000_000
    assert p.r_m_plus_r_o == 2.0 and p.true_below_r_m_plus_r_o is False
    # from the alerts: advisory 4.0 -> 5.0 s, violation 5.0 -> 7.5 s
    assert p.advisory_s == pytest.approx(1.0) and p.violation_s == pytest.approx(2.5)
    assert p.alerts_by_kind == {"advisory": 1, "clear": 1, "violation": 1}
    assert p.min_e_o_alerted == 5.5 and p.open_at_end is None
    assert p.first_violation_ns == T0 + 50 * 100_000_000 + DELAY_NS


def test_broadcaster_link_against_the_certificate(recording: Path) -> None:
    r = report_files([recording])
    b = {x.vehicle_id: x for x in r.broadcasters}
    assert b["b"].loss_rate == pytest.approx(24 / 121, abs=1e-9)  # seq span 0..120, 24 lost (4, 9, ..., 119)
    assert b["b"].exceeded == ("theta_m",)  # 0.2 > theta_m = 0.1
    assert b["b"].interval_s == pytest.approx(0.1)
    assert b["b"].delay_max_s == pytest.approx(0.02) and b["b"].certified_tau_dm == 0.05
    assert b["a"].loss_rate == 0.0 and b["a"].exceeded == ()
    assert b["a"].certified_T_s is None  # no certificate relies on a's link (no pair b <- a)


@pytest.mark.parametrize(("n_max", "flagged"), [(None, ()), (0, ("n_max", "age_bound")), (1, ())])
def test_formula_2_links_are_judged_on_loss_runs_and_held_age(
    tmp_path: Path, n_max: int | None, flagged: tuple[str, ...]
) -> None:
    """b loses one packet in five: runs of 1, and before the packet after a loss its held data is 2 T_s + delay old."""
    path = tmp_path / "runs.mcap"
    _write_scenario(path, n_max=n_max)
    r = report_files([path])
    b = next(x for x in r.broadcasters if x.vehicle_id == "b")
    assert b.longest_run == 1
    assert b.max_held_age_s == pytest.approx(2 * 0.1 + DELAY_NS / 1e9)
    assert tuple(x for x in b.exceeded if x in ("n_max", "age_bound")) == flagged
    if n_max is None:
        assert b.certified_n_max is None and b.certified_age_bound_s is None
    else:  # age bound tau_dm + (n_max + 1) T_s: 0.15 s (exceeded beyond the 0.05 s tolerance) or 0.25 s
        assert b.certified_age_bound_s == pytest.approx(0.05 + (n_max + 1) * 0.1)
        assert "longest run 1" in render_text(r)


@pytest.mark.parametrize(
    ("delay_ms", "recorded_tolerance_s", "flagged"),
    [(90, None, False), (110, None, True), (90, 0.0, True), (110, 0.1, False)],
)
def test_a_delay_counts_against_tau_dm_beyond_the_monitors_tolerance(
    tmp_path: Path, delay_ms: int, recorded_tolerance_s: float | None, flagged: bool
) -> None:
    # tau_dm = 50 ms; the monitor's default delay_tolerance_s is 50 ms, a recorded monitor's own value wins
    meta = None
    if recorded_tolerance_s is not None:
        meta = {"utm.monitor": {"monitor_config": json.dumps({"delay_tolerance_s": recorded_tolerance_s})}}
    path = tmp_path / "late.mcap"
    _write_scenario(path, delay_ns=delay_ms * 1_000_000, metadata=meta)
    r = report_files([path])
    b = next(x for x in r.broadcasters if x.vehicle_id == "b")
    assert b.delay_max_s == pytest.approx(delay_ms / 1000)
    assert ("tau_dm" in b.exceeded) is flagged
    assert "tau_dm" in r.method


@pytest.mark.slow  # matplotlib import and rendering: about 2 s
def test_outputs_text_json_html(recording: Path, tmp_path: Path) -> None:
    r = report_files([recording])
    text = render_text(r)
    assert "a <- b: VIOLATION" in text and "EXCEEDED: theta_m" in text
    doc = json.loads(render_json(r))
    assert doc["pairs"][0]["min_e_o"] == pytest.approx(4.0, abs=1e-3)
    assert doc["certificates"][0]["certificate_id"] == "cert-1"
    page = render_html(r, tmp_path / "html")
    pngs = list((tmp_path / "html").glob("*.png"))
    assert len(pngs) == 1 and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert pngs[0].name in page.read_text(encoding="utf-8")


def test_a_cut_file_is_refused_with_the_way_out(recording: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[:5000])
    with pytest.raises(DomainError, match="utm audit recover"):
        report_files([cut])
