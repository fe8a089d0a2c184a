// The side panels: active alerts, recent alert log, selected vehicle, pair values.  DOM only, no data fetching.

const MAX_ACTIVE_ROWS = 100;
const fmt = (x, d = 2) => (x == null || !Number.isFinite(x) ? "—" : Number(x).toFixed(d));

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "dataset") Object.assign(e.dataset, v);
    else if (k === "className") e.className = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

/** Active alerts: open conflicts and open assumption alerts (from the status message). */
export function renderActive(tbody, empty, status, ids, selectedPair, onPick) {
  const rows = [];
  for (const [own, obs, kind, e, radius, , cert] of status?.conflicts || []) {
    rows.push({ own, obs, kind, e, radius, cert });
  }
  for (const [own, obs, cert, reasons] of status?.assumptions || []) {
    rows.push({ own, obs, kind: "assumption_violated", e: null, radius: null, cert, reasons });
  }
  const order = { violation: 0, assumption_violated: 1, advisory: 2, uncertified: 3 };
  rows.sort((a, b) => (order[a.kind] ?? 9) - (order[b.kind] ?? 9) || (a.e ?? 1e18) - (b.e ?? 1e18));
  // rebuild the table only when its rows or their rounded values change (DOM work is the page's main cost)
  const shown = rows.slice(0, MAX_ACTIVE_ROWS);
  const signature = shown.map((r) => `${r.own},${r.obs},${r.kind},${fmt(r.e)},${r.cert}`).join(";") + `|${selectedPair}`;
  if (tbody.dataset.signature === signature) return;
  tbody.dataset.signature = signature;
  const frag = document.createDocumentFragment();
  for (const r of shown) {
    const tr = el("tr", { dataset: { kind: r.kind, own: r.own, obs: r.obs } },
      el("td", {}, r.kind === "assumption_violated" ? `link: ${r.reasons.join(", ")}` : r.kind),
      el("td", { className: "id" }, `${ids[r.own] ?? r.own} ← ${ids[r.obs] ?? r.obs}`),
      el("td", {}, fmt(r.e)),
      el("td", {}, fmt(r.radius)),
      el("td", { className: "id", title: r.cert ?? "" }, r.cert ? r.cert.slice(0, 12) : "none"));
    if (selectedPair && selectedPair[0] === r.own && selectedPair[1] === r.obs) tr.classList.add("selected");
    tr.addEventListener("click", () => onPick(r.own, r.obs));
    frag.append(tr);
  }
  if (rows.length > shown.length) {
    frag.append(el("tr", {}, el("td", { colspan: "5", className: "small" }, `… and ${rows.length - shown.length} more`)));
  }
  tbody.replaceChildren(frag);
  empty.hidden = rows.length > 0;
}

/** Prepend alerts (newest first) to the log, keeping at most `max` entries. */
export function logAlerts(list, alerts, max = 300) {
  const frag = document.createDocumentFragment();
  for (const a of alerts.slice(-max)) {
    const when = new Date(a.eval_time_ns / 1e6).toISOString().slice(11, 23);
    const pair = `${a.ownship_id} ← ${a.obstacle_id ?? "—"}`;
    const nums = a.e_o_norm != null ? ` ‖e_o‖ ${fmt(a.e_o_norm)} m vs ${fmt(a.radius)} m` : "";
    const extra = a.assumption ? ` ${a.assumption}: ${fmt(a.measured, 3)} vs ${fmt(a.certified, 3)}` : "";
    const li = el("li", { dataset: { kind: a.kind }, title: a.detail || "" },
      el("b", {}, a.kind), `${when} ${pair}${nums}${extra}`,
      a.certificate_id ? ` · cert ${a.certificate_id.slice(0, 12)}` : "");
    frag.prepend(li);
  }
  list.prepend(frag);
  while (list.children.length > max) list.lastChild.remove();
}

function kv(pairs) {
  const dl = el("dl", { className: "kv" });
  for (const [k, v] of pairs) dl.append(el("dt", {}, k), el("dd", {}, v));
  return dl;
}

/** The live part of the selected vehicle (updated every panel refresh, the rest only when fetched). */
export function renderVehicleLive(box, v) {
  let live = box.querySelector(".live");
  if (!live) { live = el("div", { className: "live" }); box.prepend(live); }
  live.replaceChildren(el("h3", {}, "live"), kv([
    ["position E, N, U", `${fmt(v.live.x, 1)}, ${fmt(v.live.y, 1)}, ${fmt(v.live.z, 1)} m`],
    ["speed", `${fmt(v.live.speed, 2)} m/s`],
    ["data age", `${fmt(v.live.age, 2)} s${v.live.stale ? " — STALE" : ""}`],
    ["registered", v.live.registered ? (v.live.complete ? "yes, complete" : "yes, incomplete parameters") : "no"],
  ]));
}

/** The selected vehicle: live values, registry parameters, links, certificates in force. */
export function renderVehicle(box, v) {
  const parts = [el("div", { className: "live" })];
  if (v.error) parts.push(el("p", { className: "small" }, v.error));
  const p = v.params;
  if (p) {
    parts.push(el("h3", {}, `parameters (${p.kind}, operator ${p.operator_id})`), kv(p.kind === "uav"
      ? [["r_m", `${fmt(p.r_m)} m`], ["l", `${fmt(p.l)} 1/s`], ["v_m", `${fmt(p.v_m)} m/s`], ["b", `${fmt(p.b)} m`], ["v_b", `${fmt(p.v_b)} m/s`]]
      : [["r_o", `${fmt(p.r_o)} m`], ["v_o", `${fmt(p.v_o)} m/s`]]));
  }
  const d = v.link?.declared;
  if (d) {
    parts.push(el("h3", {}, "declared link"), kv([
      ["T_s", `${fmt(d.T_s, 3)} s`], ["tau_dm", `${fmt(d.tau_dm, 3)} s`], ["theta_m", fmt(d.theta_m, 3)],
      ["b_o", `${fmt(d.b_o)} m`], ["v_bo", `${fmt(d.v_bo)} m/s`]]));
  }
  const m = v.measuredLive || v.link?.measured;
  if (m) {
    const live = v.measuredLive != null;
    parts.push(el("h3", {}, live ? "measured link (live, monitor)" : "measured link (registry)"), kv([
      ["samples", m.samples ?? "—"],
      ["interval", `${fmt(live ? m.interval_mean_s : m.interval_mean, 3)} s`],
      ["loss", fmt(live ? m.loss_rate : m.loss_rate, 3)],
      ["delay p50 / p99 / max", `${fmt(live ? m.delay_p50_s : m.delay_p50, 3)} / ${fmt(live ? m.delay_p99_s : m.delay_p99, 3)} / ${fmt(live ? m.delay_max_s : m.delay_max, 3)} s`],
      ...(live ? [["stale", m.stale ? "yes" : "no"]] : []),
    ]));
  }
  if (v.certs) {
    parts.push(el("h3", {}, `certificates in force (${v.certs.length})`));
    const t = el("table", {}, el("tr", {}, el("th", {}, "pair"), el("th", {}, "r_s"), el("th", {}, "r_s+r_o"), el("th", {}, "id")));
    for (const c of v.certs) {
      const tr = el("tr", { dataset: { kind: "cert" } }, el("td", { className: "id" }, `${c.ownship_id} ← ${c.obstacle_id}`),
        el("td", {}, fmt(c.r_s)), el("td", {}, fmt(c.r_s_plus_r_o)), el("td", { className: "id", title: c.id }, c.id.slice(0, 12)));
      tr.addEventListener("click", () => v.onPair?.(c.ownship_id, c.obstacle_id));
      t.append(tr);
    }
    parts.push(t);
  }
  box.replaceChildren(...parts);
  renderVehicleLive(box, v);
}
