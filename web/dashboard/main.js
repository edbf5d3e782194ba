// The live dashboard page: one EventSource on /api/events (Server-Sent Events from `hasel
// dashboard`), uPlot charts per actuator, tables of the latest values, services and counters.
//
// DOM hook for tests and scripts: every shown value is an element with data-topic,
// data-field, data-actuator, data-sample-time-ns, data-seq and data-raw (the value as
// received, full precision); #status carries data-connected and data-updates; and
// window.haselDashboard holds the counts and the last update.
//
// The e-stop button (shown when `hasel dashboard --estop` serves the page) posts to
// /api/estop at once, with no confirmation dialog: a stop only ever takes the output to 0 V.
// The answer (200 once the amplifiers report ESTOP) is shown in #estop-result (data-state
// sending / ok / error, data-http the status code) and kept in window.haselDashboard.estop.
import uPlot from "uplot";

const hook = { updates: 0, connected: false, last: null, points: {}, errors: 0, estop: [] };
window.haselDashboard = hook;
// The plotted trace of an actuator: {t_ns, q_ref_m, q_m, v_cmd_V, v_monitor_V, i_A, e_m} arrays.
hook.trace = (id) => {
  const a = actuators.get(String(id));
  if (!a) return null;
  const names = ["t_ns", "q_ref_m", "q_m", "v_cmd_V", "v_monitor_V", "i_A", "e_m"];
  return Object.fromEntries(names.map((n, c) => [n, a.cols[c].slice()]));
};

// What the table shows: [label, topic, field, scale, unit]
const ROWS = [
  ["stroke q", "hasel/eng/measurement", "q_m", 1e3, "mm"],
  ["reference q_ref", "hasel/eng/reference", "q_ref_m", 1e3, "mm"],
  ["tracking error (controller)", "hasel/eng/controller_status", "error_m", 1e3, "mm"],
  ["voltage command", "hasel/eng/voltage_command", "v_cmd_V", 1e-3, "kV"],
  ["voltage monitor", "hasel/eng/measurement", "v_monitor_V", 1e-3, "kV"],
  ["current", "hasel/eng/measurement", "i_A", 1e3, "mA"],
  ["controller mode", "hasel/eng/controller_status", "mode", null, ""],
  ["saturated", "hasel/eng/controller_status", "saturated", null, ""],
  ["latency p99", "hasel/eng/controller_status", "latency_p99_ns", 1e-3, "µs"],
  ["amplifier", "hasel/eng/amplifier_status", "state", null, ""],
  ["amplifier output", "hasel/eng/amplifier_status", "output_V", 1e-3, "kV"],
  ["amplifier reason", "hasel/eng/amplifier_status", "reason", null, ""],
];

// [title, unit, scale, series: [label, column in a trace point, colour]]
// Trace point columns: 0 t_ns, 1 q_ref_m, 2 q_m, 3 v_cmd_V, 4 v_monitor_V, 5 i_A, 6 e_m.
// Colours: Okabe-Ito (colour-blind safe).
const PLOTS = [
  ["stroke vs reference", "mm", 1e3, [["q_ref", 1, "#000000"], ["q", 2, "#0072B2"]]],
  ["voltage", "kV", 1e-3, [["command", 3, "#D55E00"], ["monitor", 4, "#009E73"]]],
  ["current", "mA", 1e3, [["i", 5, "#CC79A7"]]],
  ["tracking error q_ref − q", "mm", 1e3, [["e", 6, "#E69F00"]]],
];
const MAX_POINTS = 6000;

export function formatValue(v, scale, unit) {
  if (typeof v === "number" && scale !== null) return `${(v * scale).toFixed(4)} ${unit}`;
  if (typeof v === "boolean") return v ? "yes" : "no";
  return String(v);
}

const actuators = new Map();  // id -> {cols, plots, cells}

function el(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function makeActuator(id) {
  const box = el("div", { class: "panel", id: `actuator-${id}` });
  box.appendChild(el("h2", {}, `actuator ${id}`));
  const grid = el("div", { class: "actuator" });
  const table = el("table", { class: "latest" });
  const cells = [];
  for (const [label, topic, field] of ROWS) {
    const tr = el("tr");
    tr.appendChild(el("th", {}, label));
    const td = el("td", {
      class: "value", id: `a${id}-${topic.split("/").pop()}-${field}`,
      "data-topic": topic, "data-field": field, "data-actuator": String(id),
    }, "–");
    tr.appendChild(td);
    table.appendChild(tr);
    cells.push(td);
  }
  grid.appendChild(table);
  const cols = [[]];
  for (let c = 1; c <= 6; ++c) cols.push([]);
  const plots = PLOTS.map(([title, unit, scale, series]) => {
    const div = el("div", { class: "plot" });
    grid.appendChild(div);
    const opts = {
      title, width: 460, height: 200,
      scales: { x: { time: false } },
      axes: [{ label: "t [s]" }, { label: unit, size: 60 }],
      series: [{ label: "t [s]" }, ...series.map(([label, , stroke]) => ({ label, stroke, width: 1.5 }))],
    };
    const data = [[], ...series.map(() => [])];
    return { plot: new uPlot(opts, data, div), scale, series };
  });
  box.appendChild(grid);
  document.getElementById("actuators").appendChild(box);
  const a = { cols, plots, cells, dirty: false, t0_ns: null, box };
  actuators.set(id, a);
  return a;
}

// A lockstep rig's sample times start at 0 with the scenario; a real-time rig's are the wall
// clock (CLOCK_REALTIME, ~1.8e18 ns), plotted from the first point the page received.
const WALL_CLOCK_NS = 1e17;  // 1973: no scenario runs this long
function setTimeOrigin(a, firstNs) {
  a.t0_ns = firstNs > WALL_CLOCK_NS ? firstNs : 0;
  if (a.t0_ns) {
    const note = el("p", { class: "time-origin" },
      `t = 0 s at ${new Date(firstNs / 1e6).toISOString()} (the first point shown; a real-time rig stamps samples with the wall clock)`);
    a.box.insertBefore(note, a.box.children[1]);
  }
}

function renderPlots() {
  for (const a of actuators.values()) {
    if (!a.dirty) continue;
    a.dirty = false;
    const t = a.cols[0].map((ns) => (ns - a.t0_ns) * 1e-9);
    for (const p of a.plots) {
      p.plot.setData([t, ...p.series.map(([, col]) => a.cols[col].map((v) => v * p.scale))]);
    }
  }
}

function onUpdate(u) {
  hook.updates += 1;
  hook.last = u;
  const status = document.getElementById("status");
  status.dataset.updates = String(hook.updates);
  status.textContent = `live · ${hook.updates} updates · ${u.samples} samples`;
  for (const [id, au] of Object.entries(u.actuators)) {
    const a = actuators.get(id) || makeActuator(id);
    if (au.points.length) {
      if (a.t0_ns === null) setTimeOrigin(a, au.points[0][0]);
      for (const pt of au.points) for (let c = 0; c < 7; ++c) a.cols[c].push(pt[c]);
      const extra = a.cols[0].length - MAX_POINTS;
      if (extra > 0) for (const col of a.cols) col.splice(0, extra);
      a.dirty = true;
      hook.points[id] = a.cols[0].length;
    }
    for (const td of a.cells) {
      const s = au.latest[td.dataset.topic];
      if (!s || !(td.dataset.field in s)) continue;
      const row = ROWS.find((r) => r[1] === td.dataset.topic && r[2] === td.dataset.field);
      const v = s[td.dataset.field];
      td.dataset.raw = String(v);
      td.dataset.sampleTimeNs = s.sample_time_ns_text;
      td.dataset.seq = String(s.seq);
      td.textContent = formatValue(v, row[3], row[4]);
    }
  }
  const tbody = document.querySelector("#services tbody");
  tbody.replaceChildren(...u.services.map((s) => {
    const tr = el("tr", { "data-service": s.service, class: s.stale ? "stale" : "" });
    tr.appendChild(el("td", {}, s.service));
    tr.appendChild(el("td", { class: `state-${s.state}`, "data-state": s.state }, s.state.replace("SERVICE_", "").toLowerCase() + (s.stale ? " (stale)" : "")));
    tr.appendChild(el("td", {}, String(s.pid)));
    tr.appendChild(el("td", {}, `${(s.uptime_ns * 1e-9).toFixed(1)} s`));
    tr.appendChild(el("td", {}, `${s.age_s.toFixed(1)} s ago`));
    return tr;
  }));
  const c = u.counters;
  const set = (id, text, raw) => { const e = document.getElementById(id); e.textContent = text; e.dataset.raw = String(raw); };
  set("c-deadline_misses", String(c.deadline_misses), c.deadline_misses);
  set("c-watchdog_trips", String(c.watchdog_trips), c.watchdog_trips);
  set("c-recorder", c.recorder_source ? `${c.recorder_lost} / ${c.recorder_received}` : "no recording given", c.recorder_lost);
  set("c-observer", `${c.observer_lost} / ${c.observer_received}`, c.observer_lost);
  requestAnimationFrame(renderPlots);
}

// POSTs the e-stop and shows the dashboard server's answer (no answer within 10 s: an error).
async function postEStop() {
  const out = document.getElementById("estop-result");
  out.dataset.state = "sending";
  out.textContent = "E-STOP sent, waiting for the amplifiers…";
  let http = 0, body = null;
  try {
    const r = await fetch("api/estop", {
      method: "POST", headers: { "Content-Type": "application/json" }, body: "{}",
      signal: AbortSignal.timeout(10_000),
    });
    http = r.status;
    body = await r.json();
  } catch (e) {
    body = { error: `no answer from the dashboard: ${e}` };
  }
  hook.estop.push({ http, ...body });
  const ok = http === 200;
  out.dataset.state = ok ? "ok" : "error";
  out.dataset.http = String(http);
  const outputs = Object.entries(body.output_V || {}).map(([id, v]) => `${id}: ${(v * 1e-3).toFixed(3)} kV`).join(", ");
  out.textContent = ok
    ? `E-STOP confirmed (${body.source}): actuator ${body.stopped.join(", ")} at ESTOP, output ${outputs} (ramping to 0 V)`
    : `E-STOP NOT CONFIRMED (${http || "no answer"}): ${body.error}`;
  if (body.warning) out.textContent += ` — ${body.warning}`;
}

function showEStop(info) {
  if (!info.estop) return;
  document.getElementById("estop-panel").hidden = false;
  document.getElementById("estop").addEventListener("click", () => postEStop());
}

async function start() {
  try {
    const info = await (await fetch("api/info")).json();
    showEStop(info);
    document.getElementById("info").textContent =
      `domain ${info.domain}${info.tag ? ` · tag ${info.tag}` : ""}${info.secured ? " · secured" : ""} · partitions ${info.partitions.join(",")} · ` +
      `reads ${info.source} · ${info.update_hz} updates/s`;
  } catch (e) {
    hook.errors += 1;
  }
  const es = new EventSource("api/events");
  const status = document.getElementById("status");
  es.onopen = () => { hook.connected = true; status.dataset.connected = "true"; };
  es.onerror = () => { hook.connected = false; hook.errors += 1; status.dataset.connected = "false"; status.textContent = "disconnected (retrying)"; };
  es.onmessage = (ev) => onUpdate(JSON.parse(ev.data));
}

start();
