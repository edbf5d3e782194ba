// The dashboard's e-stop button in a real browser: `hasel rig --dashboard-estop` runs the
// five services in real time (Fig. 8 ramps, 10 s) on domain 47 over loopback; headless
// Chromium (playwright-core) opens its dashboard, waits until the amplifier drives the
// actuator, and clicks E-STOP. Asserts that:
//   - the page shows the server's answer (acknowledged) and then the amplifier's ESTOP at 0 V;
//   - the recording holds exactly two EStops: the click's (source dashboard-<user>, all
//     actuators), then that of `hasel estop --actuator 0` run beside it (which reports the
//     amplifier's ESTOP): the requests refused before them (wrong content type, a forged
//     Origin, a bad body, a read-only dashboard, and a real page of another origin in the
//     browser, by JSON fetch and by a no-cors POST) wrote nothing;
//   - every AmplifierStatus after the stop says ESTOP, the last at 0 V, and every DAC
//     command from 10 ms after it on is 0 V, for the rest of the run (> 1 s);
//   - the run's health verdict notes the e-stop;
//   - a dashboard started without --estop shows no button and answers 403.
// Keeps a screenshot after the stop in HASEL_ARTIFACT_DIR.
//
// Environment (tests/observe/CMakeLists.txt): HASEL_CLI_EXE, HASEL_NODE_MODULES,
// HASEL_ARTIFACT_DIR, HASEL_CHROMIUM, HASEL_RIG_CONFIG (deploy/services/rig_realtime.json).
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
const DOMAIN = "47";
const TAG = `dash-estop-${process.pid}`;
const ESTOP = 2;  // hasel_AMPLIFIER_ESTOP

const post = (url, body, headers) => fetch(url, { method: "POST", headers, body });

// The page's amplifier cell of `field` (data-raw), or undefined before the first status.
const ampCell = (page, field) => page.$eval(
  `td.value[data-topic="hasel/eng/amplifier_status"][data-field="${field}"]`,
  (td) => td.dataset.raw).catch(() => undefined);

test("the dashboard's e-stop button latches the amplifier at 0 V", { timeout: 240_000 }, async () => {
  const dir = mkdtempSync(path.join(os.tmpdir(), "hasel-dash-estop-"));
  mkdirSync(ARTIFACTS, { recursive: true });
  const cfg = env("HASEL_RIG_CONFIG");
  let browser = null, rig = null, readOnly = null;
  try {
    browser = await chromium.launch({ executablePath: CHROMIUM, headless: true, args: ["--no-sandbox"] });
    rig = start(["rig", "-c", cfg, "--domain", DOMAIN, "--tag", TAG, "--duration", "10", "--run-dir", dir,
      "--name", "rig", "--progress", "0", "--no-plot", "--timeout", "120", "--dashboard-estop", "--dashboard-port", "0"], "rig");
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
    let r = await post(`${url}api/estop`, "{}", { "Content-Type": "text/plain" });
    assert.equal(r.status, 415, "a POST without the JSON content type");
    r = await post(`${url}api/estop`, "{}", { ...json, Origin: "http://attacker.example" });
    assert.equal(r.status, 403, "a POST from another origin");
    r = await post(`${url}api/estop`, '{"actuator": "all"}', json);
    assert.equal(r.status, 400, "a bad body");
    assert.match((await r.json()).error, /actuator/);
    readOnly = start(["dashboard", "--domain", DOMAIN, "--tag", TAG, "--port", "0", "--duration", "60"], "read-only dashboard");
    const roUrl = await urlOf(readOnly);
    r = await post(`${roUrl}api/estop`, "{}", json);
    assert.equal(r.status, 403, "the read-only dashboard's e-stop endpoint");
    assert.match((await r.json()).error, /read-only/);
    const roPage = await browser.newPage();
    await roPage.goto(roUrl);
    await roPage.waitForSelector('#status[data-connected="true"]', { timeout: 30_000 });
    assert.equal(await roPage.$eval("#estop-panel", (e) => e.hidden), true, "the read-only page shows no button");
    // A page of another origin (the read-only dashboard's port) cannot post the e-stop: the JSON
    // POST needs a preflight, which is not answered; a "simple" no-cors POST is refused (403).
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

    // `hasel estop` beside it, on the stopped amplifier: acknowledged, and it reports ESTOP.
    const cli = start(["estop", "--domain", DOMAIN, "--tag", TAG, "--actuator", "0", "--reason", "cli test", "--timeout", "20"], "hasel estop");
    assert.equal(await cli.exited, 0, `hasel estop:\n${cli.out}`);
    assert.match(cli.out, /^e-stop from operator-\S+ for actuator 0: acknowledged by \d+ reader\(s\)$/m);
    assert.match(cli.out, /^  actuator 0: ESTOP, output 0 V \(e-stop from dashboard-/m);

    const status = await rig.exited;
    // The stop holds 0 V from mid-run to the end, so the tracking check fails: exit 4.
    assert.equal(status, 4, `hasel rig:\n${rig.out}`);
    assert.match(rig.out, /note: amplifier_output\S* was e-stopped/);
    assert.deepEqual(pageErrors, [], "no errors in the page");

    const db = path.join(dir, "rig.db");
    const stops = sql(db, "SELECT sample_time_ns || '|' || source || '|' || latched || '|' || actuator_id FROM sys_estop ORDER BY sample_time_ns;")
      .split("\n").filter((l) => l);
    assert.equal(stops.length, 2, `EStop rows (the click's, then hasel estop's): ${stops.join("; ")}`);
    assert.match(stops[1], /^\d+\|operator-\S+\|1\|0$/, "hasel estop's row");
    const [t, source, latched, actuator] = stops[0].split("|");
    assert.equal(source, info.estop_source);
    assert.equal(latched, "1");
    assert.equal(actuator, "4294967295", "all actuators");
    const tStop = BigInt(t);
    assert.ok(tStop >= clickedNs && tStop - clickedNs < 2_000_000_000n, `EStop written ${Number(tStop - clickedNs) / 1e6} ms after the click`);
    const driving = Number(sql(db, `SELECT max(output_V) FROM eng_amplifier_status WHERE sample_time_ns < ${t};`));
    assert.ok(driving > 500, `amplifier output before the stop: ${driving} V`);
    const notStopped = sql(db, `SELECT count(*) FROM eng_amplifier_status WHERE sample_time_ns > ${tStop + 10_000_000n} AND state != ${ESTOP};`);
    assert.equal(notStopped, "0", "AmplifierStatus after the stop that is not ESTOP");
    const lastOut = sql(db, "SELECT output_V FROM eng_amplifier_status ORDER BY sample_time_ns DESC LIMIT 1;");
    assert.equal(Number(lastOut), 0, "the last AmplifierStatus output");
    const [after, nonzero, spanNs] = sql(db, `SELECT count(*), sum(dac_V != 0), max(sample_time_ns) - min(sample_time_ns) ` +
      `FROM dev_dac_command WHERE sample_time_ns > ${tStop + 10_000_000n};`).split("|").map(Number);
    console.log(`dashboard e-stop: ${after} DAC commands after the stop (+10 ms) over ${(spanNs / 1e9).toFixed(2)} s, ${nonzero} non-zero`);
    assert.ok(spanNs > 1e9, "the run should go on for > 1 s after the stop");
    assert.equal(nonzero, 0, "DAC commands other than 0 V after the stop");
  } finally {
    if (browser) await browser.close();
    for (const p of [rig, readOnly]) if (p && p.status === null) p.child.kill("SIGTERM");
    for (const p of [rig, readOnly]) if (p) await p.exited;
    rmSync(dir, { recursive: true, force: true });
  }
});
