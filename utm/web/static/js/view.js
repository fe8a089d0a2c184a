// Plan view of the airspace in its local ENU frame (east right, north up), Canvas 2D.
// Drawing is batched by style (one path per style) so thousands of vehicles stay cheap;
// circles under a pixel are skipped and off-screen vehicles culled.

import { FLAG } from "./stream.js";

const LOOKAHEAD_S = 3;
const css = (name) => getComputedStyle(document.documentElement).getPropertyValue(name).trim();

export class PlanView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.cx = 0; this.cy = 0; this.scale = 4; // metres at the centre, pixels per metre
    this.fitted = false;
    this.follow = true; // keep every vehicle in view until the user pans or zooms
    this.dirty = true;
    this.colors = {};
    this.#bind();
    new ResizeObserver(() => { this.dirty = true; }).observe(canvas);
  }

  #bind() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener("pointerdown", (e) => {
      drag = { x: e.clientX, y: e.clientY, cx: this.cx, cy: this.cy, moved: false };
      this.follow = false;
      c.setPointerCapture(e.pointerId);
    });
    c.addEventListener("pointermove", (e) => {
      if (!drag) return;
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 3) { drag.moved = true; c.classList.add("dragging"); }
      this.cx = drag.cx - dx / this.scale;
      this.cy = drag.cy + dy / this.scale;
      this.dirty = true;
    });
    c.addEventListener("pointerup", (e) => {
      c.classList.remove("dragging");
      if (drag && !drag.moved) this.onClick?.(this.toWorld(e.offsetX, e.offsetY), e);
      drag = null;
    });
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.follow = false;
      const before = this.toWorld(e.offsetX, e.offsetY);
      this.scale = Math.min(2000, Math.max(1e-4, this.scale * Math.exp(-e.deltaY * 0.0015)));
      const after = this.toWorld(e.offsetX, e.offsetY);
      this.cx += before.x - after.x; this.cy += before.y - after.y;
      this.dirty = true;
    }, { passive: false });
  }

  get width() { return this.canvas.clientWidth; }
  get height() { return this.canvas.clientHeight; }
  toScreen(x, y) { return { x: this.width / 2 + (x - this.cx) * this.scale, y: this.height / 2 - (y - this.cy) * this.scale }; }
  toWorld(sx, sy) { return { x: this.cx + (sx - this.width / 2) / this.scale, y: this.cy - (sy - this.height / 2) / this.scale }; }

  /** Centre and zoom so every vehicle (with its radius) is in view. */
  fit(frame) {
    if (!frame || frame.n === 0) return;
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (let i = 0; i < frame.n; i++) {
      const r = Math.max(frame.radius[i] || 0, frame.rs[i] || 0, 5);
      const x = frame.pos[3 * i], y = frame.pos[3 * i + 1];
      x0 = Math.min(x0, x - r); x1 = Math.max(x1, x + r); y0 = Math.min(y0, y - r); y1 = Math.max(y1, y + r);
    }
    this.cx = (x0 + x1) / 2; this.cy = (y0 + y1) / 2;
    const span = Math.max(x1 - x0, y1 - y0, 20) * 1.25;
    this.scale = Math.min(this.width, this.height) / span;
    this.fitted = true;
    this.dirty = true;
  }

  #outOfView(f) {
    const m = 20; // px
    for (let i = 0; i < f.n; i++) {
      const p = this.toScreen(f.pos[3 * i], f.pos[3 * i + 1]);
      const r = Math.max(f.radius[i] || 0, f.rs[i] || 0) * this.scale;
      if (p.x - r < m || p.y - r < m || p.x + r > this.width - m || p.y + r > this.height - m) return true;
    }
    return false;
  }

  /** Nearest vehicle index in `frame` to world point p within 12 px, or -1. */
  pick(frame, p) {
    let best = -1, bestD = (12 / this.scale) ** 2;
    for (let i = 0; i < (frame?.n || 0); i++) {
      const dx = frame.pos[3 * i] - p.x, dy = frame.pos[3 * i + 1] - p.y, d = dx * dx + dy * dy;
      if (d < bestD) { best = i; bestD = d; }
    }
    return best;
  }

  draw(s) {
    const { canvas, ctx } = this;
    const dpr = window.devicePixelRatio || 1;
    const w = this.width, h = this.height;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    // read once: getComputedStyle after a DOM change forces a style recalculation
    const col = this.colors.text ? this.colors : Object.assign(this.colors, {
      bg: css("--bg"), uav: css("--uav"), obstacle: css("--obstacle"), own: css("--own"), stale: css("--stale"),
      adv: css("--adv"), vio: css("--vio"), unc: css("--unc"), rs: css("--rs"), text: css("--text"), muted: css("--muted"),
    });
    ctx.fillStyle = col.bg; ctx.fillRect(0, 0, w, h);
    this.#grid(col);
    const f = s.frame;
    if (f) {
      if (!this.fitted || (this.follow && this.#outOfView(f))) this.fit(f);
      this.#conflicts(s, col);
      this.#vehicles(s, col);
    }
    this.#scaleBar(col);
    this.dirty = false;
  }

  #grid(col) {
    const { ctx } = this;
    const step = niceStep(120 / this.scale);
    const a = this.toWorld(0, this.height), b = this.toWorld(this.width, 0);
    ctx.strokeStyle = "#1b242b"; ctx.lineWidth = 1; ctx.beginPath();
    for (let x = Math.ceil(a.x / step) * step; x <= b.x; x += step) { const sx = this.toScreen(x, 0).x; ctx.moveTo(sx, 0); ctx.lineTo(sx, this.height); }
    for (let y = Math.ceil(a.y / step) * step; y <= b.y; y += step) { const sy = this.toScreen(0, y).y; ctx.moveTo(0, sy); ctx.lineTo(this.width, sy); }
    ctx.stroke();
    const o = this.toScreen(0, 0);
    ctx.fillStyle = col.muted; ctx.fillText("ENU origin", o.x + 4, o.y - 4);
    ctx.strokeStyle = col.muted; ctx.beginPath(); ctx.moveTo(o.x - 5, o.y); ctx.lineTo(o.x + 5, o.y); ctx.moveTo(o.x, o.y - 5); ctx.lineTo(o.x, o.y + 5); ctx.stroke();
  }

  #scaleBar(col) {
    const { ctx } = this;
    const metres = niceStep(140 / this.scale);
    const px = metres * this.scale;
    const x = this.width - px - 16, y = this.height - 18;
    ctx.strokeStyle = col.text; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(x, y - 5); ctx.lineTo(x, y); ctx.lineTo(x + px, y); ctx.lineTo(x + px, y - 5); ctx.stroke();
    ctx.fillStyle = col.text; ctx.textAlign = "center";
    ctx.fillText(metres >= 1000 ? `${metres / 1000} km` : `${metres} m`, x + px / 2, y - 7);
    ctx.textAlign = "start";
    ctx.fillStyle = col.muted; ctx.fillText("N ↑", this.width - 34, 40);
  }

  #conflicts(s, col) {
    const { ctx } = this;
    const f = s.frame;
    // one path per kind: hundreds of open pairs cost three strokes, not hundreds
    const styles = {
      violation: { color: col.vio, width: 3, dash: [] },
      advisory: { color: col.adv, width: 2, dash: [] },
      uncertified: { color: col.unc, width: 1.5, dash: [4, 4] },
    };
    for (const [kind, st] of Object.entries(styles)) {
      ctx.strokeStyle = st.color; ctx.lineWidth = st.width; ctx.setLineDash(st.dash);
      ctx.beginPath();
      for (const [own, obs, k] of s.status?.conflicts || []) {
        if (k !== kind) continue;
        const a = s.indexOfRow(own), b = s.indexOfRow(obs);
        if (a < 0 || b < 0) continue;
        const pa = this.toScreen(f.pos[3 * a], f.pos[3 * a + 1]), pb = this.toScreen(f.pos[3 * b], f.pos[3 * b + 1]);
        ctx.moveTo(pa.x, pa.y); ctx.lineTo(pb.x, pb.y);
        if (kind === "violation") { ctx.moveTo(pa.x + 10, pa.y); ctx.arc(pa.x, pa.y, 10, 0, 2 * Math.PI); }
      }
      ctx.stroke();
    }
    ctx.setLineDash([]);
  }

  #vehicles(s, col) {
    const { ctx } = this;
    const f = s.frame, scale = this.scale, w = this.width, h = this.height;
    const many = f.n > 300;
    const groups = { phys: [], rs: [], vel: [], dots: new Map(), stale: [], own: [], labels: [] };
    for (let i = 0; i < f.n; i++) {
      const p = this.toScreen(f.pos[3 * i], f.pos[3 * i + 1]);
      const rPx = (f.radius[i] || 0) * scale, rsPx = (f.rs[i] || 0) * scale;
      const reach = Math.max(rPx, rsPx, 8);
      if (p.x < -reach || p.y < -reach || p.x > w + reach || p.y > h + reach) continue;
      const fl = f.flags[i];
      const stale = (fl & FLAG.stale) !== 0;
      if (rPx >= 1) groups.phys.push(p.x, p.y, rPx, stale ? 1 : 0);
      if (rsPx >= 1) groups.rs.push(p.x, p.y, rsPx);
      const vx = f.vel[3 * i] * LOOKAHEAD_S * scale, vy = f.vel[3 * i + 1] * LOOKAHEAD_S * scale;
      if (vx * vx + vy * vy >= 4) groups.vel.push(p.x, p.y, p.x + vx, p.y - vy, stale ? 1 : 0);
      const color = stale ? col.stale : (fl & FLAG.uav) ? col.uav : col.obstacle;
      if (!groups.dots.has(color)) groups.dots.set(color, []);
      groups.dots.get(color).push(p.x, p.y);
      if (fl & FLAG.own) groups.own.push(p.x, p.y);
      if (stale) groups.stale.push(p.x, p.y);
      if (!many || f.rows[i] === s.selectedRow) groups.labels.push(i, p.x, p.y);
    }
    // physical radius r_m / r_o: solid (dashed grey when stale)
    for (const staleOnly of [0, 1]) {
      ctx.strokeStyle = staleOnly ? col.stale : col.text; ctx.lineWidth = 1.2;
      ctx.setLineDash(staleOnly ? [3, 3] : []);
      ctx.beginPath();
      const g = groups.phys;
      for (let k = 0; k < g.length; k += 4) {
        if (g[k + 3] !== staleOnly) continue;
        ctx.moveTo(g[k] + g[k + 2], g[k + 1]); ctx.arc(g[k], g[k + 1], g[k + 2], 0, 2 * Math.PI);
      }
      ctx.stroke();
    }
    // certified r_s: dashed
    ctx.strokeStyle = col.rs; ctx.lineWidth = 1; ctx.setLineDash([6, 4]); ctx.beginPath();
    for (let k = 0; k < groups.rs.length; k += 3) {
      const g = groups.rs; ctx.moveTo(g[k] + g[k + 2], g[k + 1]); ctx.arc(g[k], g[k + 1], g[k + 2], 0, 2 * Math.PI);
    }
    ctx.stroke(); ctx.setLineDash([]);
    // velocity vectors
    ctx.lineWidth = 1.5;
    for (const staleOnly of [0, 1]) {
      ctx.strokeStyle = staleOnly ? col.stale : col.text; ctx.beginPath();
      const g = groups.vel;
      for (let k = 0; k < g.length; k += 5) { if (g[k + 4] !== staleOnly) continue; ctx.moveTo(g[k], g[k + 1]); ctx.lineTo(g[k + 2], g[k + 3]); }
      ctx.stroke();
    }
    // markers
    const dot = many ? 2 : 3.5;
    for (const [color, g] of groups.dots) {
      ctx.fillStyle = color; ctx.beginPath();
      for (let k = 0; k < g.length; k += 2) { ctx.moveTo(g[k] + dot, g[k + 1]); ctx.arc(g[k], g[k + 1], dot, 0, 2 * Math.PI); }
      ctx.fill();
    }
    ctx.strokeStyle = col.own; ctx.lineWidth = 2; ctx.beginPath();
    for (let k = 0; k < groups.own.length; k += 2) { const g = groups.own; ctx.moveTo(g[k] + dot + 3, g[k + 1]); ctx.arc(g[k], g[k + 1], dot + 3, 0, 2 * Math.PI); }
    ctx.stroke();
    // selection
    for (const row of [s.selectedRow, s.pair?.[1]]) {
      const i = row == null ? -1 : s.indexOfRow(row);
      if (i < 0) continue;
      const p = this.toScreen(f.pos[3 * i], f.pos[3 * i + 1]);
      ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(p.x, p.y, dot + 7, 0, 2 * Math.PI); ctx.stroke();
    }
    // labels
    ctx.fillStyle = col.text; ctx.font = "11px system-ui, sans-serif";
    for (let k = 0; k < groups.labels.length; k += 3) {
      const i = groups.labels[k];
      const label = s.ids[f.rows[i]] ?? `#${f.rows[i]}`;
      const stale = (f.flags[i] & FLAG.stale) ? " (stale)" : "";
      ctx.fillText(label + stale, groups.labels[k + 1] + 7, groups.labels[k + 2] - 7);
    }
  }
}

/** 1, 2 or 5 times a power of ten, the largest not above x. */
export function niceStep(x) {
  const p = 10 ** Math.floor(Math.log10(Math.max(x, 1e-9)));
  const m = x / p;
  return (m >= 5 ? 5 : m >= 2 ? 2 : 1) * p;
}
