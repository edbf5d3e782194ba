// `hasel foxglove` with a client built on npm @foxglove/ws-protocol (FoxgloveClient over
// Node.js's WebSocket): connects to ws://127.0.0.1:<port> while a short lockstep `hasel rig`
// runs on domain 228, checks the advertised channels (JSON schema from the IDL fields),
// subscribes to Measurement and checks that the received samples are the recorded ones.
// Run with node --experimental-websocket (Node 20; Node 22 has WebSocket by default).
import { test } from "node:test";
import assert from "node:assert/strict";
import { createRequire } from "node:module";
import { mkdtempSync, rmSync } from "node:fs";
import os from "node:os";
import path from "node:path";
import { env, sleep, start, sql } from "./harness.mjs";

const require = createRequire(path.join(env("HASEL_NODE_MODULES"), "noop.js"));
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const TAG = `foxglove-${process.pid}`;

test("Foxglove WebSocket bridge streams Measurement to a @foxglove/ws-protocol client", { timeout: 240_000 }, async () => {
  assert.equal(typeof WebSocket, "function", "run node with --experimental-websocket");
  const dir = mkdtempSync(path.join(os.tmpdir(), "hasel-foxglove-"));
  const fox = start(["foxglove", "--domain", "228", "--tag", TAG, "--port", "0"]);
  let client = null;
  try {
    const end = Date.now() + 30_000;
    let url;
    while (!(url = (fox.out.match(/ws:\/\/127\.0\.0\.1:\d+/) || [])[0])) {
      assert.ok(fox.status === null && Date.now() < end, `no URL from hasel foxglove: ${fox.out}`);
      await sleep(50);
    }
    client = new FoxgloveClient({ ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) });
    const channels = new Map();
    const received = [];
    let serverInfo = null;
    let measurementSub = null;
    client.on("serverInfo", (i) => { serverInfo = i; });
    client.on("advertise", (chs) => {
      for (const c of chs) channels.set(c.id, c);
      const m = chs.find((c) => c.topic === "hasel/eng/measurement");
      if (m && measurementSub === null) measurementSub = client.subscribe(m.id);
    });
    client.on("message", ({ subscriptionId, timestamp, data }) => {
      if (subscriptionId !== measurementSub) return;
      received.push({ timestamp, text: new TextDecoder().decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength)) });
    });
    while (measurementSub === null) {
      assert.ok(Date.now() < end, "no advertise with the Measurement channel");
      await sleep(50);
    }
    assert.ok(serverInfo && serverInfo.supportedEncodings.includes("json"));
    assert.equal(channels.size, 14, "one channel per rig topic");
    const meas = [...channels.values()].find((c) => c.topic === "hasel/eng/measurement");
    assert.equal(meas.encoding, "json");
    assert.equal(meas.schemaEncoding, "jsonschema");
    assert.deepEqual(Object.keys(JSON.parse(meas.schema).properties).sort(),
      ["seq", "sample_time_ns", "source_time_ns", "actuator_id", "q_m", "i_A", "v_monitor_V", "q_est_m",
        "p_est_kgmps", "Q_est_C", "flags"].sort());

    const rig = start(["rig", "--domain", "228", "--tag", TAG, "--duration", "1", "--run-dir", dir, "--name", "rig",
      "--progress", "0", "--timeout", "180"]);
    assert.equal(await rig.exited, 0, rig.out);
    await sleep(500);
    const db = path.join(dir, "rig.db");
    const rows = new Map(sql(db, "SELECT seq || '|' || sample_time_ns || '|' || printf('%!.17g', q_m) FROM " +
      "eng_measurement WHERE actuator_id=0;").split("\n").map((l) => { const [s, t, q] = l.split("|"); return [s, { t, q: Number(q) }]; }));
    assert.ok(received.length >= 100, `received ${received.length} Measurement messages`);
    for (const m of received) {
      const j = JSON.parse(m.text);
      const r = rows.get(String(j.seq));
      assert.ok(r, `seq ${j.seq} not recorded`);
      assert.equal(m.text.match(/"sample_time_ns":(\d+)/)[1], r.t);
      assert.equal(String(m.timestamp), r.t, "frame timestamp = sample_time_ns");
      assert.ok(j.q_m === r.q, `q_m at seq ${j.seq}: ${j.q_m} vs ${r.q}`);  // === : the recording keeps no sign of 0
    }
    console.log(`foxglove: ${received.length} of ${rows.size} recorded Measurement samples received, all equal to the recording`);
  } finally {
    if (client) client.close();
    if (fox.status === null) fox.child.kill("SIGTERM");
    await fox.exited;
    rmSync(dir, { recursive: true, force: true });
  }
});
