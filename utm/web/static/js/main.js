// Boot: ask for the key, open the stream, keep the latest frame and status, draw on animation frames.

import { ApiError, makeApi } from "./api.js";
import { logAlerts, renderActive, renderVehicle, renderVehicleLive } from "./panels.js";
import { PairSeries } from "./series.js";
import { FLAG, openStream } from "./stream.js";
import { PlanView } from "./view.js";

const KEY = "utm.key";
const $ = (id) => document.getElementById(id);

const state = {
  ids: [], idIndex: new Map(), frame: null, status: null, hello: null,
  rowIndex: new Map(), // track row -> index in the current frame
  selectedRow: null, pair: null, vehicle: null,
  indexOfRow(row) { return this.rowIndex.get(row) ?? -1; },
};
window.utmPage = state; // for the end-to-end test and the curious (state.selectVehicle, state.selectPair below)

const api = makeApi(() => sessionStorage.getItem(KEY) || "");
const view = new PlanView($("map"));
const series = new PairSeries($("series"));
let stream = null;
let uiDirty = true;

function setConn(s, text) { $("conn").dataset.state = s; $("conn").textContent = text; }

function askKey(error = "") {
  $("login-error").textContent = error;
  $("key-input").value = "";
  if (!$("login").open) $("login").showModal();
}

$("login-form").addEventListener("submit", () => {
  sessionStorage.setItem(KEY, $("key-input").value.trim());
  connect();
});
$("logout").addEventListener("click", () => { sessionStorage.removeItem(KEY); stream?.close(); setConn("idle", "signed out"); askKey(); });
$("fit").addEventListener("click", () => { view.follow = true; view.fit(state.frame); });
$("source-select").addEventListener("change", () => connect());
$("speed-select").addEventListener("change", () => {
  const x = Number($("speed-select").value);
  stream?.send({ type: "speed", x });
  if (state.hello?.source.kind === "replay") setConn("open", `replay ×${x}`);
});

function streamPath() {
  const rec = $("source-select").value;
  $("speed-select").disabled = !rec; // live runs at the monitor's pace
  if (!rec) return "/v1/live";
  return `/v1/replay?recording=${encodeURIComponent(rec)}&speed=${Number($("speed-select").value)}`;
}

let retryMs = 0, retryTimer = null;

function connect() {
  clearTimeout(retryTimer);
  const key = sessionStorage.getItem(KEY);
  if (!key) { askKey(); return; }
  stream?.close();
  Object.assign(state, { ids: [], frame: null, status: null, rowIndex: new Map(), selectedRow: null, pair: null });
  state.idIndex = new Map();
  series.reset(null);
  $("alert-log").replaceChildren();
  view.fitted = false;
  setConn("connecting", "connecting…");
  if ($("source-select").options.length === 1) loadRecordings(); // also when no monitor runs here
  stream = openStream(streamPath(), key, {
    onHello(h) {
      state.hello = h;
      retryMs = 0;
      setConn("open", h.source.kind === "replay" ? `replay ×${h.source.speed}` : "live");
      $("source-label").textContent = h.source.kind === "replay" ? `replay: ${h.source.recording}` : `live airspace ${h.source.airspace}`;
      $("who").textContent = h.operator_id ? `${h.role} ${h.operator_id}` : h.role;
      if (h.source.kind === "live") loadHistory();
    },
    onIds(m) {
      for (let k = 0; k < m.ids.length; k++) { state.ids[m.from + k] = m.ids[k]; state.idIndex.set(m.ids[k], m.from + k); }
    },
    onFrame(f) {
      state.frame = f;
      state.rowIndex = new Map();
      for (let i = 0; i < f.n; i++) state.rowIndex.set(f.rows[i], i);
      view.dirty = true; uiDirty = true;
    },
    onStatus(s) {
      state.status = s;
      const w = s.watch;
      if (w && state.pair && w.own === state.pair[0] && w.obs === state.pair[1]) {
        series.add(s.t, w.e_o, w.radius);
        $("pair-values").textContent = `‖e_o‖ ${fmtn(w.e_o)} m · r_s + r_o ${fmtn(w.radius)} m · r_s ${fmtn(w.r_s)} m · ${w.kind} · certificate ${w.certificate_id ?? "none"}`;
      }
      uiDirty = true;
    },
    onAlerts(m) {
      logAlerts($("alert-log"), m.items);
      for (const a of m.items) {
        const own = state.idIndex.get(a.ownship_id), obs = state.idIndex.get(a.obstacle_id);
        if (state.pair && own === state.pair[0] && obs === state.pair[1]) series.mark(a.eval_time_ns / 1e9, a.kind, a.e_o_norm);
      }
    },
    onLink(report) { if (state.vehicle && report.vehicle_id === state.vehicle.id) { state.vehicle.measuredLive = report; showVehicle(); } },
    onEnd() { setConn("closed", "replay ended"); },
    onError(e) { console.warn("stream error", e.error, e.detail); },
    onClose(code, reason) {
      if (code === 4401) { sessionStorage.removeItem(KEY); askKey(reason || "unknown API key"); }
      if (code !== 1000) setConn("closed", `closed: ${reason || code}`);
      // the service restarted or the network blinked: try again, slower each time (not for refusals)
      if (![1000, 4400, 4401, 4403, 4404].includes(code) && !$("source-select").value) {
        retryMs = Math.min(2 * retryMs || 1000, 15000);
        setConn("closed", `closed: ${reason || code} — retrying in ${Math.round(retryMs / 1000)} s`);
        retryTimer = setTimeout(connect, retryMs);
      }
    },
  });
}

const fmtn = (x) => (x == null ? "—" : Number(x).toFixed(2));

async function loadRecordings() {
  try {
    const recs = await api.recordings(); // 403 for operator keys: then no replays are offered
    const sel = $("source-select");
    if (sel.options.length > 1) return;
    for (const r of recs.filter((x) => x.finished)) sel.append(new Option(`replay ${r.name}`, r.name));
  } catch (e) { if (!(e instanceof ApiError)) console.warn(e); }
}

async function loadHistory() {
  try {
    const page = await api.alerts(-1, 200);
    logAlerts($("alert-log"), page.items);
  } catch (e) { if (!(e instanceof ApiError)) console.warn(e); }
}

// -- selection ---------------------------------------------------------------------------

view.onClick = (p, ev) => {
  const i = view.pick(state.frame, p);
  if (i < 0) return;
  const row = state.frame.rows[i];
  if (ev.shiftKey && state.selectedRow != null && row !== state.selectedRow) selectPair(state.selectedRow, row);
  else selectVehicle(row);
};

function selectPair(own, obs) {
  state.pair = [own, obs];
  series.reset(state.pair);
  $("pair-label").textContent = `${state.ids[own] ?? own} ← ${state.ids[obs] ?? obs}`;
  $("pair-values").textContent = "";
  stream?.send({ type: "watch", own, obs });
  if (state.hello?.source.kind === "live") {
    api.alerts(-1, 1000).then((page) => {
      for (const a of page.items) {
        if (a.ownship_id === state.ids[own] && a.obstacle_id === state.ids[obs]) series.mark(a.eval_time_ns / 1e9, a.kind, a.e_o_norm);
      }
    }).catch(() => {});
  }
  uiDirty = true; view.dirty = true;
}

async function selectVehicle(row) {
  state.selectedRow = row;
  const id = state.ids[row];
  state.vehicle = { id, row, onPair: (a, b) => { const ra = state.idIndex.get(a), rb = state.idIndex.get(b); if (ra != null && rb != null) selectPair(ra, rb); } };
  $("vehicle-label").textContent = id ?? `#${row}`;
  stream?.send({ type: "select", vehicle_id: id });
  view.dirty = true;
  showVehicle();
  const v = state.vehicle;
  const [params, link, certs] = await Promise.allSettled([api.vehicle(id), api.link(id), api.certificates(id)]);
  if (state.vehicle !== v) return;
  if (params.status === "fulfilled") v.params = params.value;
  else v.error = params.reason.status === 404 ? "not registered" : params.reason.status === 403 ? "another operator's vehicle: details not visible with this key" : String(params.reason);
  if (link.status === "fulfilled") v.link = link.value;
  if (certs.status === "fulfilled") v.certs = certs.value.items.filter((c) => c.status === "valid");
  showVehicle();
}

function showVehicle(liveOnly = false) {
  const v = state.vehicle;
  if (!v) return;
  const i = state.indexOfRow(v.row), f = state.frame;
  v.live = i < 0 ? {} : {
    x: f.pos[3 * i], y: f.pos[3 * i + 1], z: f.pos[3 * i + 2], age: f.age[i],
    speed: Math.hypot(f.vel[3 * i], f.vel[3 * i + 1], f.vel[3 * i + 2]),
    stale: (f.flags[i] & FLAG.stale) !== 0, registered: (f.flags[i] & FLAG.registered) !== 0, complete: (f.flags[i] & FLAG.complete) !== 0,
  };
  if (liveOnly) renderVehicleLive($("vehicle-details"), v);
  else renderVehicle($("vehicle-details"), v);
}

// -- drawing -----------------------------------------------------------------------------

let lastPanel = 0;
function frame(now) {
  if (view.dirty) view.draw(state);
  if (series.dirty) series.draw();
  if (uiDirty && now - lastPanel > 200) { // DOM panels at most 5 times a second
    lastPanel = now; uiDirty = false;
    const f = state.frame;
    let stale = 0;
    if (f) for (let i = 0; i < f.n; i++) if (f.flags[i] & FLAG.stale) stale++;
    $("vehicle-count").textContent = f ? f.n : 0;
    $("stale-count").textContent = stale;
    $("conflict-count").textContent = state.status?.conflicts.length ?? 0;
    $("clock").textContent = f ? new Date(f.t * 1000).toISOString().slice(11, 23) + " UTC" : "—";
    renderActive($("active-alerts").tBodies[0], $("active-empty"), state.status, state.ids, state.pair, selectPair);
    if (state.vehicle) showVehicle(true);
  }
  requestAnimationFrame(frame);
}
state.selectVehicle = selectVehicle;
state.selectPair = selectPair;
state.seriesPoints = () => series.t.length;
state.view = view;
requestAnimationFrame(frame);
connect();
