// The live dashboard in a real browser: Debian's headless Chromium (driven by playwright-core)
// opens `hasel dashboard` while `hasel rig` runs a short lockstep Fig. 8 on its own domain
// (223) and tag, over loopback. Asserts that the values the page shows (DOM hook: data-raw,
// data-sample-time-ns of each value cell, and the plotted trace) equal the recording's rows of
// the same sample time, that the page got >= 20 updates/s, and that the services' heartbeats
// are listed; keeps two screenshots (mid-run and final) in HASEL_ARTIFACT_DIR.
//
// Environment (set by tests/observe/CMakeLists.txt): HASEL_CLI_EXE, HASEL_NODE_MODULES,
// HASEL_ARTIFACT_DIR, HASEL_CHROMIUM.
import { test } from "node:test";
import assert from "node:assert/strict";
import { createRequire } from "node:module";
import { mkdirSync, mkdtempSync, rmSync } from "node:fs";
import os from "node:os";
import path from "node:path";
import { env, sleep, start, until, urlOf, sql } from "./harness.mjs";

const require = createRequire(path.join(env("HASEL_NODE_MODULES"), "noop.js"));
const { chromium } = require("playwright-core");
const ARTIFACTS = env("HASEL_ARTIFACT_DIR");
const CHROMIUM = process.env.HASEL_CHROMIUM || "/usr/bin/chromium";
const DOMAIN = "223";
const TAG = `dash-browser-${process.pid}`;

// Every value cell of the page: topic, field, actuator, sample time, seq, raw value, text.
const readCells = (page) => page.$$eval("td.value[data-sample-time-ns]", (tds) => tds.map((td) => ({
  topic: td.dataset.topic, field: td.dataset.field, actuator: td.dataset.actuator,
  t: td.dataset.sampleTimeNs, seq: td.dataset.seq, raw: td.dataset.raw, text: td.textContent,
})));

const TABLES = {
  "hasel/eng/measurement": "eng_measurement",
  "hasel/eng/reference": "eng_reference",
  "hasel/eng/voltage_command": "eng_voltage_command",
  "hasel/eng/controller_status": "eng_controller_status",
  "hasel/eng/amplifier_status": "eng_amplifier_status",
};
const SCALE = { q_m: [1e3, "mm"], q_ref_m: [1e3, "mm"], error_m: [1e3, "mm"], v_cmd_V: [1e-3, "kV"],
  v_monitor_V: [1e-3, "kV"], i_A: [1e3, "mA"], output_V: [1e-3, "kV"], latency_p99_ns: [1e-3, "µs"] };

// Each numeric cell against the recorded row of its topic, actuator, sample time and seq.
function checkCells(db, cells, label) {
  let checked = 0;
  for (const c of cells) {
    if (!(c.field in SCALE)) continue;
    const table = TABLES[c.topic];
    assert.ok(table, `${label}: unexpected topic ${c.topic}`);
    const rec = sql(db, `SELECT printf('%!.17g', "${c.field}") FROM ${table} WHERE actuator_id=${Number(c.actuator)} ` +
      `AND sample_time_ns=${c.t} AND seq=${Number(c.seq)};`);
    assert.notEqual(rec, "", `${label}: ${c.topic}.${c.field} at t=${c.t} seq=${c.seq} is not in the recording`);
    const recorded = Number(rec.split("\n")[0]);
    // ===, not Object.is: SQLite stores -0.0 as 0.
    assert.ok(Number(c.raw) === recorded, `${label}: ${c.topic}.${c.field} at t=${c.t}: page ${c.raw}, recording ${rec}`);
    const [scale, unit] = SCALE[c.field];
    assert.equal(c.text, `${(recorded * scale).toFixed(4)} ${unit}`, `${label}: text of ${c.topic}.${c.field}`);
    checked += 1;
  }
  return checked;
}

test("dashboard in headless Chromium shows the values of the recording", { timeout: 240_000 }, async () => {
  const dir = mkdtempSync(path.join(os.tmpdir(), "hasel-dash-"));
  mkdirSync(ARTIFACTS, { recursive: true });
  const db = path.join(dir, "rig.db");
  const dash = start(["dashboard", "--domain", DOMAIN, "--tag", TAG, "--port", "0", "--recording", db], "dashboard");
  let rig = null;
  let browser = null;
  try {
    const url = await urlOf(dash);
    browser = await chromium.launch({ executablePath: CHROMIUM, headless: true, args: ["--no-sandbox"] });
    const page = await browser.newPage({ viewport: { width: 1500, height: 1000 } });
    const pageErrors = [];
    page.on("pageerror", (e) => pageErrors.push(String(e)));
    await page.goto(url);
    await page.waitForSelector('#status[data-connected="true"]', { timeout: 30_000 });

    // SSE rate, measured by the page's own counter over 2 s of wall time.
    const u0 = await page.evaluate(() => window.haselDashboard.updates);
    const t0 = Date.now();
    await sleep(2000);
    const u1 = await page.evaluate(() => window.haselDashboard.updates);
    const rate = (u1 - u0) / ((Date.now() - t0) / 1000);
    console.log(`dashboard: ${rate.toFixed(1)} updates/s received by the page`);
    assert.ok(rate >= 20, `page received ${rate.toFixed(1)} updates/s, >= 20 expected`);

    rig = start(["rig", "--domain", DOMAIN, "--tag", TAG, "--duration", "4", "--run-dir", dir, "--name", "rig",
      "--progress", "0", "--timeout", "180"], "rig");
    // Mid-run: as soon as the page has plotted a few hundred ms of the run.
    await until("trace points on the page", async () => {
      if (rig.status !== null) return true;
      return (await page.evaluate(() => window.haselDashboard.points["0"] || 0)) >= 60;
    }, 120_000);
    const liveRunning = rig.status === null;
    const liveCells = await readCells(page);
    const liveServices = await page.$$eval("#services tbody tr", (trs) => trs.map((tr) => tr.dataset.service));
    await page.screenshot({ path: path.join(ARTIFACTS, "dashboard_live.png") });
    console.log(`dashboard: mid-run snapshot (rig ${liveRunning ? "running" : "already done"}): ` +
      `${liveCells.length} cells, services ${liveServices.join(" ")}`);

    const status = await rig.exited;
    assert.equal(status, 0, `hasel rig failed:\n${rig.out}`);
    await sleep(1000);  // the last updates of the run reach the page
    const finalCells = await readCells(page);
    const trace = await page.evaluate(() => window.haselDashboard.trace(0));
    await page.screenshot({ path: path.join(ARTIFACTS, "dashboard_final.png") });

    const nLive = checkCells(db, liveCells, "mid-run");
    const nFinal = checkCells(db, finalCells, "final");
    assert.ok(nLive >= 6 && nFinal >= 6, `numeric cells checked: mid-run ${nLive}, final ${nFinal}`);
    // The final cells show the last samples of the run.
    const last = sql(db, "SELECT max(sample_time_ns) FROM eng_measurement WHERE actuator_id=0;");
    const q = finalCells.find((c) => c.topic === "hasel/eng/measurement" && c.field === "q_m");
    assert.equal(q.t, last, "final stroke cell is the last recorded measurement");
    // ... and the newest command and reference of the run, not one of an earlier burst.
    for (const [topic, field] of [["hasel/eng/voltage_command", "v_cmd_V"], ["hasel/eng/reference", "q_ref_m"]]) {
      const newest = sql(db, `SELECT max(sample_time_ns) FROM ${TABLES[topic]} WHERE actuator_id=0;`);
      const cell = finalCells.find((c) => c.topic === topic && c.field === field);
      assert.ok(cell, `no final ${topic} cell`);
      assert.equal(cell.t, newest, `final ${topic} cell is the last recorded sample`);
    }

    // Plotted points: stroke, monitor and current are the recorded Measurement of their time.
    assert.ok(trace && trace.t_ns.length > 100, `trace has ${trace ? trace.t_ns.length : 0} points`);
    const step = Math.max(1, Math.floor(trace.t_ns.length / 25));
    for (let k = 0; k < trace.t_ns.length; k += step) {
      const row = sql(db, `SELECT printf('%!.17g|%!.17g|%!.17g', q_m, v_monitor_V, i_A) FROM eng_measurement ` +
        `WHERE actuator_id=0 AND sample_time_ns=${trace.t_ns[k]};`);
      assert.notEqual(row, "", `trace point t=${trace.t_ns[k]} not recorded`);
      const [rq, rv, ri] = row.split("\n")[0].split("|").map(Number);
      assert.ok(trace.q_m[k] === rq, `trace q_m at ${trace.t_ns[k]}: ${trace.q_m[k]} vs ${rq}`);
      assert.ok(trace.v_monitor_V[k] === rv, `trace v_monitor_V at ${trace.t_ns[k]}`);
      assert.ok(trace.i_A[k] === ri, `trace i_A at ${trace.t_ns[k]}`);
    }
    // Every plotted command and reference is the recorded one of the same sample time (the
    // command the controller computed from that measurement), not an older one: a lockstep rig
    // runs faster than real time, so the recorder takes many ticks in one drain.
    const rows = (table, col) => new Map(sql(db, `SELECT sample_time_ns || '|' || printf('%!.17g', ${col}) ` +
      `FROM ${table} WHERE actuator_id=0;`).split("\n").map((l) => l.split("|")).map(([t, v]) => [t, Number(v)]));
    const cmds = rows("eng_voltage_command", "v_cmd_V");
    const refs = rows("eng_reference", "q_ref_m");
    let wrongCmd = 0, checkedCmd = 0;
    const wrongRef = [];
    for (let k = 0; k < trace.t_ns.length; ++k) {
      const t = String(trace.t_ns[k]);
      if (!cmds.has(t)) continue;  // a row the recorder lost (its losses are shown and counted)
      ++checkedCmd;
      if (trace.v_cmd_V[k] !== cmds.get(t)) ++wrongCmd;
      if (refs.has(t) && trace.q_ref_m[k] !== refs.get(t)) wrongRef.push(`${t}: ${trace.q_ref_m[k]} vs ${refs.get(t)}`);
    }
    assert.ok(checkedCmd >= 0.9 * trace.t_ns.length, `only ${checkedCmd} of ${trace.t_ns.length} points have a recorded command`);
    assert.deepEqual(wrongRef, [], `plotted references that are not the recorded one of their sample time`);
    assert.equal(wrongCmd, 0, `${wrongCmd} of ${checkedCmd} plotted commands are not the recorded command of their sample time`);
    // Decimation: one point per >= 5 ms of sample time.
    for (let k = 1; k < trace.t_ns.length; ++k) assert.ok(trace.t_ns[k] - trace.t_ns[k - 1] >= 5e6);

    // Heartbeats of every process of the rig were shown.
    for (const s of ["recorder", "plant_simulator", "controller", "amplifier_output", "sensor_acquisition", "reference_generator"]) {
      assert.ok(liveServices.some((n) => n.startsWith(s)) || !liveRunning, `service ${s} listed mid-run: ${liveServices}`);
    }
    const recLost = await page.$eval("#c-recorder", (e) => e.textContent);
    console.log(`dashboard: recorder losses shown: ${recLost}; trace ${trace.t_ns.length} points`);
    assert.match(recLost, /^\d+ \/ \d+$/);
    assert.deepEqual(pageErrors, [], "no errors in the page");
  } finally {
    if (browser) await browser.close();
    if (rig && rig.status === null) rig.child.kill("SIGTERM");
    if (dash.status === null) dash.child.kill("SIGTERM");
    await dash.exited;
    if (rig) await rig.exited;
    rmSync(dir, { recursive: true, force: true });
  }
});
