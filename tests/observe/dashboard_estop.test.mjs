// The operator's e-stops against the five services in real time (Fig. 8 ramps) on domain 47
// over loopback, in two runs:
// 1. `hasel rig --dashboard-estop` (10 s): headless Chromium (playwright-core) opens its
//    dashboard, waits until the amplifier drives the actuator, and clicks E-STOP. Asserts that
//    the answer is confirmed (the amplifier's own ESTOP) and the page shows ESTOP at 0 V; that
//    the recording holds exactly one EStop, the click's (source dashboard-<user>, all
//    actuators): the requests refused before it (a forged Origin, a read-only dashboard, and a
//    real page of another origin in the browser, by JSON fetch and by a no-cors POST, each
//    logged as 403) wrote nothing; that every AmplifierStatus after the stop says ESTOP, the
//    last at 0 V, every DAC command from 10 ms after it is 0 V for the rest of the run
//    (> 1 s), and the run's verdict notes the e-stop; a dashboard without --estop shows no
//    button and answers 403.
// 2. `hasel rig` (6 s): once the read-only dashboard shows the amplifier ACTIVE above 0.5 kV,
//    `hasel estop --actuator 0` exits 0 reporting ESTOP, and the recording's DAC commands are
//    0 V from 10 ms after its EStop on.
// Keeps a screenshot after the click in HASEL_ARTIFACT_DIR.
//
// Environment (tests/observe/CMakeLists.txt): HASEL_CLI_EXE, HASEL_NODE_MODULES,
// HASEL_ARTIFACT_DIR, HASEL_CHROMIUM, HASEL_RIG_CONFIG (deploy/services/rig_realtime.json).
import { test } from "node:test";
import assert from "node:assert/strict";
import { createRequire } from "node:module";
import { mkdirSync, mkdtempSync, readFileSync, rmSync } from "node:fs";
import os from "node:os";
import path from "node:path";
import { env, sleep, start, until, urlOf, sql } from "./harness.mjs";

const require = createRequire(path.join(env("HASEL_NODE_MODULES"), "noop.js"));
const { chromium } = require("playwright-core");
const ARTIFACTS = env("HASEL_ARTIFACT_DIR");
const CHROMIUM = process.env.HASEL_CHROMIUM || "/usr/bin/chromium";
const DOMAIN = "47";
const TAG = `dash-estop-${process.pid}`;
const ESTOP = 2;  // hasel_AMPLIFIER_ESTOP

const post = (url, body, headers) => fetch(url, { method: "POST", headers, body });

// The page's amplifier cell of `field` (data-raw), or undefined before the first status.
const ampCell = (page, field) => page.$eval(
  `td.value[data-topic="hasel/eng/amplifier_status"][data-field="${field}"]`,
  (td) => td.dataset.raw).catch(() => undefined);

// The recording's EStop rows; asserts the amplifier drove the actuator before the first and
// held 0 V from 10 ms after it to the end (> 1 s of DAC commands).
function checkStopped(db, label) {
  const stops = sql(db, "SELECT sample_time_ns || '|' || source || '|' || latched || '|' || actuator_id FROM sys_estop ORDER BY sample_time_ns;")
    .split("\n").filter((l) => l).map((l) => l.split("|"));
  assert.equal(stops.length, 1, `${label}: EStop rows ${stops.map((r) => r.join("|")).join("; ")}`);
  const tStop = BigInt(stops[0][0]);
  const driving = Number(sql(db, `SELECT max(output_V) FROM eng_amplifier_status WHERE sample_time_ns < ${tStop};`));
  assert.ok(driving > 500, `${label}: amplifier output before the stop: ${driving} V`);
  const notStopped = sql(db, `SELECT count(*) FROM eng_amplifier_status WHERE sample_time_ns > ${tStop + 10_000_000n} AND state != ${ESTOP};`);
  assert.equal(notStopped, "0", `${label}: AmplifierStatus after the stop that is not ESTOP`);
  const lastOut = sql(db, "SELECT output_V FROM eng_amplifier_status ORDER BY sample_time_ns DESC LIMIT 1;");
  assert.equal(Number(lastOut), 0, `${label}: the last AmplifierStatus output`);
  const [after, nonzero, spanNs] = sql(db, `SELECT count(*), sum(dac_V != 0), max(sample_time_ns) - min(sample_time_ns) ` +
    `FROM dev_dac_command WHERE sample_time_ns > ${tStop + 10_000_000n};`).split("|").map(Number);
  console.log(`${label}: ${after} DAC commands after the stop (+10 ms) over ${(spanNs / 1e9).toFixed(2)} s, ${nonzero} non-zero`);
  assert.ok(spanNs > 1e9, `${label}: the run should go on for > 1 s after the stop`);
  assert.equal(nonzero, 0, `${label}: DAC commands other than 0 V after the stop`);
  return { tStop, source: stops[0][1], latched: stops[0][2], actuator: stops[0][3] };
}

test("the dashboard's e-stop button and hasel estop latch the amplifier at 0 V", { timeout: 240_000 }, async () => {
  const dir = mkdtempSync(path.join(os.tmpdir(), "hasel-dash-estop-"));
  mkdirSync(ARTIFACTS, { recursive: true });
  const cfg = env("HASEL_RIG_CONFIG");
  let browser = null, rig = null, readOnly = null, rig2 = null;
  const rigArgs = (name, duration) => ["rig", "-c", cfg, "--domain", DOMAIN, "--tag", TAG, "--duration", duration,
    "--run-dir", path.join(dir, name), "--name", "rig", "--progress", "0", "--no-plot", "--timeout", "120"];
  try {
    browser = await chromium.launch({ executablePath: CHROMIUM, headless: true, args: ["--no-sandbox"] });
    rig = start([...rigArgs("button", "10"), "--dashboard-estop", "--dashboard-port", "0"], "rig");
    const url = await urlOf(rig, 60_000);
    const info = await (await fetch(`${url}api/info`)).json();
    assert.equal(info.estop, true, "api/info of a --dashboard-estop dashboard");
    assert.match(info.estop_source, /^dashboard-/);

    const page = await browser.newPage({ viewport: { width: 1500, height: 1000 } });
    const pageErrors = [];
    page.on("pageerror", (e) => pageErrors.push(String(e)));
    await page.goto(url);
    await page.waitForSelector("#estop", { state: "visible", timeout: 30_000 });

    // Requests the server must refuse, and which must write nothing.
    const json = { "Content-Type": "application/json" };
    let r = await post(`${url}api/estop`, "{}", { ...json, Origin: "http://attacker.example" });
    assert.equal(r.status, 403, "a POST from another origin");
    readOnly = start(["dashboard", "--domain", DOMAIN, "--tag", TAG, "--port", "0", "--duration", "90"], "read-only dashboard");
    const roUrl = await urlOf(readOnly);
    r = await post(`${roUrl}api/estop`, "{}", json);
    assert.equal(r.status, 403, "the read-only dashboard's e-stop endpoint");
    assert.match((await r.json()).error, /read-only/);
    const roPage = await browser.newPage();
    await roPage.goto(roUrl);
    await roPage.waitForSelector('#status[data-connected="true"]', { timeout: 30_000 });
    assert.equal(await roPage.$eval("#estop-panel", (e) => e.hidden), true, "the read-only page shows no button");
    // A page of another origin (the read-only dashboard's port) cannot stop the rig: its JSON
    // POST needs a preflight, which is not answered; its no-cors POST carries its Origin (403).
    const crossOrigin = await roPage.evaluate(async (u) => {
      const out = {};
      try {
        await fetch(`${u}api/estop`, { method: "POST", headers: { "Content-Type": "application/json" }, body: "{}" });
        out.json = "sent";
      } catch (e) {
        out.json = "blocked";
      }
      const r = await fetch(`${u}api/estop`, { method: "POST", mode: "no-cors", body: "{}" });
      out.noCors = r.type;
      return out;
    }, url);
    assert.deepEqual(crossOrigin, { json: "blocked", noCors: "opaque" }, "a cross-origin page's POSTs");
    await roPage.close();

    // The amplifier drives the actuator (> 0.5 kV, ACTIVE) before the click.
    await until("the amplifier driving the actuator on the page", async () => {
      if (rig.status !== null) throw new Error(`the rig ended before the click:\n${rig.out}`);
      const [state, out] = [await ampCell(page, "state"), await ampCell(page, "output_V")];
      return state === "AMPLIFIER_ACTIVE" && Number(out) > 500;
    }, 60_000);
    const clickedNs = BigInt(Date.now()) * 1_000_000n;
    await page.click("#estop");
    await page.waitForSelector('#estop-result[data-state="ok"]', { timeout: 10_000 });
    const answer = await page.evaluate(() => window.haselDashboard.estop.at(-1));
    assert.equal(answer.http, 200);
    assert.equal(answer.acknowledged, true);
    assert.equal(answer.confirmed, true);
    assert.deepEqual(answer.stopped, [0]);
    assert.ok(answer.matched >= 1, `matched ${answer.matched}`);
    await until("ESTOP at 0 V on the page", async () =>
      (await ampCell(page, "state")) === "AMPLIFIER_ESTOP" && Number(await ampCell(page, "output_V")) === 0, 10_000);
    await page.screenshot({ path: path.join(ARTIFACTS, "dashboard_estop.png") });
    console.log(`dashboard e-stop: ${await page.$eval("#estop-result", (e) => e.textContent)}`);

    const status = await rig.exited;
    // The stop holds 0 V from mid-run to the end, so the tracking check fails: exit 4.
    assert.equal(status, 4, `hasel rig:\n${rig.out}`);
    assert.match(rig.out, /note: amplifier_output\S* was e-stopped/);
    assert.deepEqual(pageErrors, [], "no errors in the page");
    const dashLog = readFileSync(path.join(dir, "button", "logs", "dashboard.log"), "utf8");
    const refused = dashLog.split("\n").filter((l) => / -> 403 .*origin http:\/\/(attacker\.example|127\.0\.0\.1:\d+)/.test(l));
    assert.equal(refused.length, 2, `the dashboard's log of the refused origins:\n${dashLog}`);

    const s1 = checkStopped(path.join(dir, "button", "rig.db"), "dashboard e-stop");
    assert.equal(s1.source, info.estop_source);
    assert.equal(s1.latched, "1");
    assert.equal(s1.actuator, "4294967295", "all actuators");
    assert.ok(s1.tStop >= clickedNs && s1.tStop - clickedNs < 2_000_000_000n, `EStop written ${Number(s1.tStop - clickedNs) / 1e6} ms after the click`);

    // 2. `hasel estop` on an amplifier that is driving the actuator.
    rig2 = start(rigArgs("cli", "6"), "rig 2");
    await until("the amplifier of the second run driving the actuator", async () => {
      if (rig2.status !== null) throw new Error(`the second rig ended before hasel estop:\n${rig2.out}`);
      const st = await (await fetch(`${roUrl}api/state`)).json();
      const a = ((st.actuators || {})["0"] || {}).latest || {};
      const amp = a["hasel/eng/amplifier_status"];
      return amp && amp.state === "AMPLIFIER_ACTIVE" && amp.output_V > 500;  // rig 1's last status is ESTOP
    }, 60_000);
    const cli = start(["estop", "--domain", DOMAIN, "--tag", TAG, "--actuator", "0", "--reason", "cli test", "--timeout", "20"], "hasel estop");
    assert.equal(await cli.exited, 0, `hasel estop:\n${cli.out}`);
    assert.match(cli.out, /^e-stop from operator-\S+ for actuator 0: acknowledged by \d+ reader\(s\)$/m);
    assert.match(cli.out, /^  actuator 0: ESTOP, output (0 V|\S+ V, ramping to 0 V) \(e-stop from operator-\S+: cli test\)$/m);
    assert.equal(await rig2.exited, 4, `hasel rig (second run):\n${rig2.out}`);
    const s2 = checkStopped(path.join(dir, "cli", "rig.db"), "hasel estop");
    assert.match(s2.source, /^operator-/);
    assert.equal(s2.actuator, "0");
  } finally {
    if (browser) await browser.close();
    for (const p of [rig, rig2, readOnly]) if (p && p.status === null) p.child.kill("SIGTERM");
    for (const p of [rig, rig2, readOnly]) if (p) await p.exited;
    rmSync(dir, { recursive: true, force: true });
  }
});
