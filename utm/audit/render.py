"""The audit report as text, JSON, and an HTML page with distance-versus-time plots (matplotlib, Agg).

The plots follow the paper's distance-versus-time figures: the true
distance (where ground truth was recorded), the estimated ``||e_o||``, and
the radius lines ``r_s + r_o`` and ``r_m + r_o``; the monitor's alerts are
marked on the ``||e_o||`` curve.
"""

from __future__ import annotations

import datetime as dt
import html
import json
import math
from pathlib import Path
from typing import Any

from utm.audit.report import AuditReport, PairReport, PairSeries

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


def _verdict(p: PairReport) -> str:
    if p.true_below_r_m_plus_r_o:
        return "COLLISION (true distance < r_m + r_o)"
    if p.e_o_below_radius or p.alerts_by_kind.get("violation"):
        return "VIOLATION (||e_o|| < r_s + r_o)"
    if p.alerts_by_kind.get("advisory"):
        return "advisory"
    return "clear"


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
            f"  {p.ownship_id} <- {p.obstacle_id}: {_verdict(p)}\n"
            f"    min ||e_o|| {_f(p.min_e_o)} at {_ts(p.min_e_o_at_ns)} vs r_s + r_o {_f(p.r_s_plus_r_o)}"
            f"   (alerted min {_f(p.min_e_o_alerted)})\n"
            f"    advisory {_f(p.advisory_s, ' s', 2)}   violation {_f(p.violation_s, ' s', 2)}"
            f"   first violation {_ts(p.first_violation_ns)}   alerts {p.alerts_by_kind}"
            + (f"   OPEN AT END: {p.open_at_end}" if p.open_at_end else "")
            + f"\n    min true distance {_f(p.min_true_distance)} at {_ts(p.min_true_distance_at_ns)}"
            f" vs r_m + r_o {_f(p.r_m_plus_r_o)}" + "".join(f"\n    note: {n}" for n in p.notes)
        )
    lines += ["", "broadcasters: measured vs certified"]
    for b in r.broadcasters:
        lines.append(
            f"  {b.vehicle_id}: {b.samples} samples,"
            f" interval {_f(b.interval_s, ' s')} (T_s {_f(b.certified_T_s, ' s')}),"
            f" loss {_f(b.loss_rate)} (theta_m {_f(b.certified_theta_m)}),"
            f" delay p50/p99/max {_f(b.delay_p50_s)}/{_f(b.delay_p99_s)}/{_f(b.delay_max_s)} s"
            f" (tau_dm {_f(b.certified_tau_dm, ' s')})" + (f"  EXCEEDED: {', '.join(b.exceeded)}" if b.exceeded else "")
        )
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
        if p.r_s_plus_r_o is not None:
            ax.axhline(p.r_s_plus_r_o, color="tab:red", ls="--", lw=1.0, label=r"$r_s + r_o$")
        if p.r_m_plus_r_o is not None:
            ax.axhline(p.r_m_plus_r_o, color="tab:gray", ls=":", lw=1.2, label=r"$r_m + r_o$")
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
            f"<tr><td>{e(p.ownship_id)} &lt;- {e(p.obstacle_id)}</td>"
            + "".join(
                f"<td>{e(str(x))}</td>"
                for x in (
                    _verdict(p),
                    _f(p.min_e_o),
                    _f(p.r_s_plus_r_o),
                    _f(p.min_e_o_alerted),
                    _f(p.advisory_s, "", 2),
                    _f(p.violation_s, "", 2),
                    _f(p.min_true_distance),
                    _f(p.r_m_plus_r_o),
                )
            )
            + "</tr>"
        )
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
                str(b.samples),
                f"{_f(b.interval_s)} / {_f(b.certified_T_s)}",
                f"{_f(b.loss_rate)} / {_f(b.certified_theta_m)}",
                f"{_f(b.delay_max_s)} / {_f(b.certified_tau_dm)}",
                ", ".join(b.exceeded) or "-",
            )
        )
        + "</tr>"
        for b in r.broadcasters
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
<table><tr><th>pair</th><th>verdict</th><th>min ||e_o||</th><th>r_s + r_o</th><th>alerted min</th>
<th>advisory s</th><th>violation s</th><th>min true distance</th><th>r_m + r_o</th></tr>
{"".join(rows)}</table>
<h2>Distance versus time</h2>
{"".join(figures) or "<p>nothing to plot</p>"}
<h2>Broadcasters: measured / certified</h2>
<table><tr><th>vehicle</th><th>samples</th><th>interval / T_s (s)</th><th>loss / theta_m</th>
<th>max delay / tau_dm (s)</th><th>exceeded</th></tr>{"".join(links)}</table>
<h2>Certificates</h2>
<table><tr><th>id</th><th>pair</th><th>r_s</th><th>r_s + r_o</th><th>from</th><th>until</th><th>ended by</th></tr>
{"".join(certs)}</table>
<h2>Method</h2><ul>{method}</ul>
</body></html>
"""
    path = out_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
