"""The audit report as text, JSON, and an HTML page with distance-versus-time plots (matplotlib, Agg).

The plots follow the paper's distance-versus-time figures: the true
distance (where ground truth was recorded), the estimated ``||e_o||``, and
the radius lines ``r_s + r_o`` and ``r_m + r_o`` drawn as steps that follow
the certificate in force (a dotted vertical line and the certificate's
short id at each change); the monitor's alerts are marked on the
``||e_o||`` curve.
"""

from __future__ import annotations

import datetime as dt
import html
import json
import math
from pathlib import Path
from typing import Any

from utm.audit.report import AuditReport, BroadcasterReport, LinkSegment, PairPeriod, PairReport, PairSeries

__all__ = ["render_html", "render_json", "render_text"]

_MAX_PLOTS = 50


def _ts(ns: int | None) -> str:
    if ns is None:
        return "-"
    return dt.datetime.fromtimestamp(ns / 1e9, tz=dt.UTC).isoformat(timespec="milliseconds")


def _f(x: float | None, unit: str = "", digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}{unit}"


_VERDICTS = {
    "collision": "COLLISION (true distance < r_m + r_o)",
    "violation": "VIOLATION (||e_o|| < r_s + r_o)",
    "advisory": "advisory",
    "clear": "clear",
    "uncertified": "UNCERTIFIED (no certificate in force)",
    "no data": "no data",
}


def _verdict(p: PairReport | PairPeriod) -> str:
    return _VERDICTS.get(p.verdict, p.verdict)


def _short(cid: str | None) -> str:
    return "none" if cid is None else cid[:8]


def _signed(x: float | None) -> str:
    return "-" if x is None else f"{x:+.3f}"


def _span(from_ns: int | None, until_ns: int | None) -> str:
    a = _ts(from_ns) if from_ns is not None else "before the recording"
    b = _ts(until_ns) if until_ns is not None else "after the recording"
    return f"{a} .. {b}"


def _period_text(q: PairPeriod) -> str:
    return (
        f"    certificate {_short(q.certificate_id)}  {_span(q.from_ns, q.until_ns)}: {_verdict(q)}\n"
        f"      min ||e_o|| {_f(q.min_e_o)} at {_ts(q.min_e_o_at_ns)} vs r_s + r_o {_f(q.r_s_plus_r_o)}"
        f"  margin {_signed(q.margin)}   (alerted min {_f(q.min_e_o_alerted)}; {q.e_o_samples} samples)\n"
        f"      advisory {_f(q.advisory_s, ' s', 2)}   violation {_f(q.violation_s, ' s', 2)}"
        f"   first violation {_ts(q.first_violation_ns)}   alerts {q.alerts_by_kind}\n"
        f"      min true distance {_f(q.min_true_distance)} at {_ts(q.min_true_distance_at_ns)}"
        f" vs r_m + r_o {_f(q.r_m_plus_r_o)}  margin {_signed(q.true_margin)}"
        + (
            f"\n      the recording {'proves' if q.proof_margin >= 0 else 'cannot prove'} the pair apart throughout"
            f" (Theorem A on the recorded broadcasts): margin {_signed(q.proof_margin)} at {_ts(q.proof_margin_at_ns)}"
            if q.proof_margin is not None
            else ""
        )
        + "".join(f"\n      note: {n}" for n in q.notes)
    )


def _link_text(b: BroadcasterReport | LinkSegment) -> str:
    return (
        f"interval {_f(b.interval_s, ' s')} (T_s {_f(b.certified_T_s, ' s')}),"
        f" loss {_f(b.loss_rate)} (theta_m {_f(b.certified_theta_m)}),"
        f" delay p50/p99/max {_f(b.delay_p50_s)}/{_f(b.delay_p99_s)}/{_f(b.delay_max_s)} s"
        f" (tau_dm {_f(b.certified_tau_dm, ' s')})"
        + (
            f", longest run {b.longest_run} (n_max {_f(b.certified_n_max, '', 0)}),"
            f" held age max {_f(b.max_held_age_s, ' s')} (bound {_f(b.certified_age_bound_s, ' s')})"
            if b.certified_n_max is not None
            else ""
        )
        + (f"  EXCEEDED: {', '.join(b.exceeded)}" if b.exceeded else "")
    )


def render_text(r: AuditReport) -> str:
    """A plain-text report for a terminal."""
    lines = [
        f"audit of {', '.join(r.files)}",
        f"airspace {r.airspace}   formula {r.formula}   service {r.service_version}",
        f"from {_ts(r.start_ns)} to {_ts(r.end_ns)}   {r.messages} messages   recorder drops {r.recorder_dropped}",
        f"alerts {r.alerts_by_kind or '{}'}   rejections {r.rejections_by_kind or '{}'}",
        "",
        "directed pairs (ownship <- obstacle); m, s",
    ]
    for p in r.pairs:
        lines.append(
            f"  {p.ownship_id} <- {p.obstacle_id}: {_verdict(p)}"
            f"  (worst period: certificate {_short(p.certificate_id)}, margin {_signed(p.margin)})"
            f"   advisory {_f(p.advisory_s, ' s', 2)}   violation {_f(p.violation_s, ' s', 2)}"
            + (f"   OPEN AT END: {p.open_at_end}" if p.open_at_end else "")
        )
        lines += [_period_text(q) for q in p.periods]
    lines += ["", "broadcasters: measured vs certified (per segment between restarts)"]
    for b in r.broadcasters:
        if len(b.segments) < 2:
            lines.append(f"  {b.vehicle_id}: {b.samples} samples, {_link_text(b)}")
            continue
        lines.append(
            f"  {b.vehicle_id}: {b.samples} samples, {b.restarts} restart(s);"
            f" pooled: interval {_f(b.interval_s, ' s')},"
            f" loss {_f(b.loss_rate)}, delay p50/p99/max {_f(b.delay_p50_s)}/{_f(b.delay_p99_s)}/{_f(b.delay_max_s)} s;"
            + (
                " no certificate relies on its link"
                if not any(g.certificate_ids for g in b.segments)
                else " each segment against its own certificates:"
                + (f"  EXCEEDED: {', '.join(b.exceeded)}" if b.exceeded else " within them")
            )
        )
        lines += [
            f"    segment {g.index} seq {g.first_seq}..{g.last_seq} {_span(g.from_ns, g.until_ns)}"
            f" (certificates {', '.join(_short(c) for c in g.certificate_ids) or 'none'}): {g.samples} samples,"
            f" {_link_text(g)}"
            for g in b.segments
        ]
    lines += ["", "certificates in force"]
    for c in r.certificates:
        lines.append(
            f"  {c.certificate_id}: {c.ownship_id} <- {c.obstacle_id} r_s {_f(c.r_s)} r_s + r_o {_f(c.r_s_plus_r_o)}"
            f" from {_ts(c.in_force_from_ns) if c.in_force_from_ns else 'before the recording'}"
            f" until {_ts(c.in_force_until_ns) if c.in_force_until_ns else 'after the recording'}"
            + (f" ({c.ended_by})" if c.ended_by else "")
        )
    lines += ["", "method"] + [f"  {k}: {v}" for k, v in r.method.items()]
    return "\n".join(lines) + "\n"


def _clean(doc: Any) -> Any:
    if isinstance(doc, float):
        return doc if math.isfinite(doc) else None
    if isinstance(doc, dict):
        return {k: _clean(v) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [_clean(v) for v in doc]
    return doc


def render_json(r: AuditReport) -> str:
    """The report as a JSON document (no NaN: missing numbers are ``null``)."""
    return json.dumps(_clean(r.to_dict()), indent=2, sort_keys=True) + "\n"


def _step_line(s: PairSeries, pick: str) -> tuple[list[float], list[float]]:
    """x, y of a radius drawn as steps over the periods (NaN breaks where no certificate or value applies)."""
    xs: list[float] = []
    ys: list[float] = []
    for k, st in enumerate(s.steps):
        y = st.r_s_plus_r_o if pick == "r_s" else st.r_m_plus_r_o
        if k and (xs and xs[-1] != st.t_from_s):
            xs.append(math.nan)
            ys.append(math.nan)
        xs += [st.t_from_s, st.t_until_s]
        ys += [math.nan if y is None else y] * 2
    return xs, ys


def _radius_steps(ax: Any, s: PairSeries) -> None:
    """``r_s + r_o`` and ``r_m + r_o`` as steps following the certificate in force, each change marked."""
    for pick, style, label in (
        ("r_s", {"color": "tab:red", "ls": "--", "lw": 1.0}, r"$r_s + r_o$ (certificate in force)"),
        ("r_m", {"color": "tab:gray", "ls": ":", "lw": 1.2}, r"$r_m + r_o$"),
    ):
        xs, ys = _step_line(s, pick)
        if any(math.isfinite(y) for y in ys):
            ax.plot(xs, ys, label=label, **style)
    for k, st in enumerate(s.steps):
        if k:
            ax.axvline(st.t_from_s, color="tab:purple", ls=":", lw=0.8)
        if st.r_s_plus_r_o is not None:
            ax.annotate(
                f"{_short(st.certificate_id)}: {st.r_s_plus_r_o:.2f} m",
                (st.t_from_s, st.r_s_plus_r_o),
                textcoords="offset points",
                xytext=(3, -10),
                fontsize=7,
                color="tab:red",
                bbox={"fc": "white", "alpha": 0.8, "lw": 0, "pad": 1},
                zorder=1,
            )


def _plot(p: PairReport, s: PairSeries, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=100)
    try:
        if s.t_true.size:
            ax.plot(s.t_true, s.d_true, color="black", lw=1.2, label=r"true distance $\|p - p_o\|$")
        if s.t_e_o.size:
            ax.plot(s.t_e_o, s.e_o, color="tab:blue", lw=1.2, label=r"$\|e_o\|$ (estimated)")
        _radius_steps(ax, s)
        colours = {"advisory": "tab:orange", "violation": "tab:red", "clear": "tab:green"}
        for kind, colour in colours.items():
            pick = [i for i, k in enumerate(s.kinds_alerts) if k == kind]
            if pick:
                ax.scatter(
                    s.t_alerts[pick],
                    s.e_o_alerts[pick],
                    color=colour,
                    marker="o",
                    s=25,
                    zorder=3,
                    label=f"alert: {kind}",
                )
        ax.set_xlabel("time since the first broadcast (s)")
        ax.ticklabel_format(axis="x", useOffset=False)
        ax.set_ylabel("distance (m)")
        ax.set_title(f"{p.ownship_id} <- {p.obstacle_id}")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(path, format="png")
    finally:
        plt.close(fig)


def render_html(r: AuditReport, out_dir: Path) -> Path:
    """Write ``index.html`` and one PNG per plotted pair into ``out_dir``; return the page's path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    e = html.escape
    rows, figures = [], []
    plotted = 0
    for p in r.pairs:
        rows.append(
            f"<tr><th>{e(p.ownship_id)} &lt;- {e(p.obstacle_id)}</th><th>all</th><th>{e(_verdict(p))}</th>"
            f'<th colspan="8">worst period: certificate {e(_short(p.certificate_id))}, margin {_signed(p.margin)}</th>'
            "</tr>"
        )
        rows += [
            "<tr><td></td>"
            + "".join(
                f"<td>{e(str(x))}</td>"
                for x in (
                    f"{_short(q.certificate_id)} ({_span(q.from_ns, q.until_ns)})",
                    _verdict(q),
                    _f(q.min_e_o),
                    _f(q.r_s_plus_r_o),
                    _signed(q.margin),
                    _f(q.min_e_o_alerted),
                    _f(q.advisory_s, "", 2),
                    _f(q.violation_s, "", 2),
                    _f(q.min_true_distance),
                    _f(q.r_m_plus_r_o),
                )
            )
            + "</tr>"
            for q in p.periods
        ]
        s = r.series.get((p.ownship_id, p.obstacle_id))
        if s is not None and (s.t_e_o.size or s.t_true.size) and plotted < _MAX_PLOTS:
            name = f"pair_{p.ownship_id}__{p.obstacle_id}.png"
            _plot(p, s, out_dir / name)
            figures.append(
                f'<figure><img src="{e(name)}" alt="{e(name)}"><figcaption>{e(_verdict(p))}</figcaption></figure>'
            )
            plotted += 1
    links = [
        "<tr>"
        + "".join(
            f"<td>{e(x)}</td>"
            for x in (
                b.vehicle_id,
                name,
                str(g.samples),
                f"{_f(g.interval_s)} / {_f(g.certified_T_s)}",
                f"{_f(g.loss_rate)} / {_f(g.certified_theta_m)}",
                f"{_f(g.delay_max_s)} / {_f(g.certified_tau_dm)}",
                f"{g.longest_run} / {_f(g.certified_n_max, '', 0)}",
                f"{_f(g.max_held_age_s)} / {_f(g.certified_age_bound_s)}",
                ", ".join(g.exceeded) or "-",
            )
        )
        + "</tr>"
        for b in r.broadcasters
        for name, g in [("all", b)] + ([] if len(b.segments) < 2 else [(f"segment {x.index}", x) for x in b.segments])
    ]
    certs = [
        f"<tr><td>{e(c.certificate_id)}</td><td>{e(c.ownship_id)} &lt;- {e(c.obstacle_id)}</td><td>{_f(c.r_s)}</td>"
        f"<td>{_f(c.r_s_plus_r_o)}</td><td>{e(_ts(c.in_force_from_ns))}</td><td>{e(_ts(c.in_force_until_ns))}</td>"
        f"<td>{e(c.ended_by)}</td></tr>"
        for c in r.certificates
    ]
    method = "".join(f"<li><b>{e(k)}</b>: {e(v)}</li>" for k, v in r.method.items())
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>utm audit: {e(r.airspace)}</title>
<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px}}
figure{{display:inline-block;margin:0.5em}}img{{max-width:800px}}</style></head><body>
<h1>Audit of airspace {e(r.airspace)}</h1>
<p>{e(", ".join(r.files))}<br>from {e(_ts(r.start_ns))} to {e(_ts(r.end_ns))}, {r.messages} messages,
formula {e(r.formula)}, service {e(r.service_version)}, recorder drops {e(str(r.recorder_dropped))}</p>
<p>alerts {e(json.dumps(r.alerts_by_kind))}; rejections {e(json.dumps(r.rejections_by_kind))}</p>
<h2>Directed pairs (m, s)</h2>
<table><tr><th>pair</th><th>certificate period</th><th>verdict</th><th>min ||e_o||</th><th>r_s + r_o</th>
<th>margin</th><th>alerted min</th><th>advisory s</th><th>violation s</th><th>min true distance</th>
<th>r_m + r_o</th></tr>
{"".join(rows)}</table>
<h2>Distance versus time</h2>
{"".join(figures) or "<p>nothing to plot</p>"}
<h2>Broadcasters: measured / certified</h2>
<table><tr><th>vehicle</th><th>segment</th><th>samples</th><th>interval / T_s (s)</th><th>loss / theta_m</th>
<th>max delay / tau_dm (s)</th><th>longest run / n_max</th><th>held age max / bound (s)</th>
<th>exceeded</th></tr>{"".join(links)}</table>
<h2>Certificates</h2>
<table><tr><th>id</th><th>pair</th><th>r_s</th><th>r_s + r_o</th><th>from</th><th>until</th><th>ended by</th></tr>
{"".join(certs)}</table>
<h2>Method</h2><ul>{method}</ul>
</body></html>
"""
    path = out_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
