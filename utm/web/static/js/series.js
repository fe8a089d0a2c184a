// Time series of one directed pair, like the paper's distance figures:
// ||e_o|| (solid) against r_s + r_o (dashed red), with the alerts of the pair as markers.

const MAX_POINTS = 6000;

export class PairSeries {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.reset(null);
  }

  reset(pair) {
    this.pair = pair;
    this.t = []; this.e = []; this.r = [];
    this.marks = [];
    this.dirty = true;
  }

  add(t, e, radius) {
    if (e == null) return;
    if (this.t.length && t <= this.t[this.t.length - 1]) return;
    this.t.push(t); this.e.push(e); this.r.push(radius ?? NaN);
    if (this.t.length > MAX_POINTS) { this.t.splice(0, 1000); this.e.splice(0, 1000); this.r.splice(0, 1000); }
    this.dirty = true;
  }

  /** An alert of this pair (from the stream or the history endpoint). */
  mark(t, kind, e) {
    this.marks.push({ t, kind, e });
    if (this.marks.length > 500) this.marks.shift();
    this.dirty = true;
  }

  draw() {
    const { canvas, ctx } = this;
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr)) { canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr); }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#11181d"; ctx.fillRect(0, 0, w, h);
    ctx.fillStyle = "#8795a1"; ctx.font = "11px system-ui, sans-serif";
    this.dirty = false;
    if (!this.pair || this.t.length < 2) {
      ctx.fillText(this.pair ? "waiting for samples…" : "no pair selected", 10, 20);
      return;
    }
    const L = 40, R = 8, T = 10, B = 22;
    const t0 = this.t[0], t1 = this.t[this.t.length - 1];
    let ymax = 0;
    for (let k = 0; k < this.t.length; k++) ymax = Math.max(ymax, this.e[k], Number.isFinite(this.r[k]) ? this.r[k] : 0);
    ymax = ymax * 1.1 || 1;
    const X = (t) => L + ((t - t0) / Math.max(t1 - t0, 1e-9)) * (w - L - R);
    const Y = (v) => h - B - (v / ymax) * (h - T - B);
    // axes
    ctx.strokeStyle = "#2a343d"; ctx.lineWidth = 1; ctx.beginPath();
    ctx.moveTo(L, T); ctx.lineTo(L, h - B); ctx.lineTo(w - R, h - B); ctx.stroke();
    ctx.fillText(`${ymax.toFixed(0)} m`, 4, T + 8); ctx.fillText("0", 28, h - B);
    ctx.fillText(`${(t1 - t0).toFixed(1)} s`, w - R - 40, h - 6);
    ctx.fillText("‖e_o‖", L + 6, T + 10);
    ctx.fillStyle = "#ff3b3b"; ctx.fillText("r_s + r_o", L + 50, T + 10);
    // radius
    ctx.strokeStyle = "#ff3b3b"; ctx.setLineDash([6, 4]); ctx.beginPath();
    let pen = false;
    for (let k = 0; k < this.t.length; k++) {
      if (!Number.isFinite(this.r[k])) { pen = false; continue; }
      const x = X(this.t[k]), y = Y(this.r[k]);
      if (pen) ctx.lineTo(x, y); else ctx.moveTo(x, y);
      pen = true;
    }
    ctx.stroke(); ctx.setLineDash([]);
    // ||e_o||
    ctx.strokeStyle = "#4fa3ff"; ctx.lineWidth = 1.5; ctx.beginPath();
    for (let k = 0; k < this.t.length; k++) {
      const x = X(this.t[k]), y = Y(this.e[k]);
      if (k) ctx.lineTo(x, y); else ctx.moveTo(x, y);
    }
    ctx.stroke();
    // alerts
    for (const m of this.marks) {
      if (m.t < t0 || m.t > t1) continue;
      ctx.fillStyle = m.kind === "violation" ? "#ff3b3b" : m.kind === "advisory" ? "#ffc400" : m.kind === "clear" ? "#7ee07e" : "#c07cff";
      const x = X(m.t);
      ctx.fillRect(x - 1, T, 2, h - T - B);
    }
  }
}
