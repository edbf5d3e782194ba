// `hasel export --format mcap` read back with the npm reader @mcap/core (McapStreamReader,
// zstd chunks through fzstd, lz4 through lz4js): a short lockstep `hasel rig` (domain 227)
// is recorded, exported with each compression, and every recorded row must come back as one
// message on its topic's channel, with the JSON schema of its fields and the values of the
// recording (checked exactly on Measurement).
import { test } from "node:test";
import assert from "node:assert/strict";
import { execFileSync } from "node:child_process";
import { createRequire } from "node:module";
import { mkdtempSync, readFileSync, rmSync } from "node:fs";
import os from "node:os";
import path from "node:path";

const HASEL = process.env.HASEL_CLI_EXE;
const require = createRequire(path.join(process.env.HASEL_NODE_MODULES, "noop.js"));
const { McapStreamReader } = require("@mcap/core");
const fzstd = require("fzstd");
const lz4 = require("lz4js");

const decompressHandlers = {
  zstd: (buf, size) => fzstd.decompress(buf, new Uint8Array(Number(size))),
  lz4: (buf) => Uint8Array.from(lz4.decompress(buf)),
};

function readMcap(file) {
  const reader = new McapStreamReader({ decompressHandlers, includeChunks: true });
  reader.append(new Uint8Array(readFileSync(file)));
  const schemas = new Map(), channels = new Map(), perTopic = new Map(), messages = [];
  const compressions = new Set();
  for (let r; (r = reader.nextRecord());) {
    if (r.type === "Schema") schemas.set(r.id, r);
    else if (r.type === "Channel") channels.set(r.id, r);
    else if (r.type === "Message") {
      const ch = channels.get(r.channelId);
      perTopic.set(ch.topic, (perTopic.get(ch.topic) || 0) + 1);
      messages.push({ topic: ch.topic, partition: ch.metadata.get("partition") || "", data: r.data });
    } else if (r.type === "Chunk") compressions.add(r.compression);
  }
  assert.ok(reader.done(), `${file}: reader did not reach the footer`);
  return { schemas, channels, perTopic, messages, compressions };
}

const sql = (db, q) => execFileSync("sqlite3", ["-readonly", db, q], { encoding: "utf8" }).trim();

test("MCAP export reads back with @mcap/core (zstd, lz4, none)", { timeout: 240_000 }, () => {
  const dir = mkdtempSync(path.join(os.tmpdir(), "hasel-mcap-"));
  try {
    execFileSync(HASEL, ["rig", "--domain", "227", "--tag", `mcap-${process.pid}`, "--duration", "0.5",
      "--run-dir", dir, "--name", "rig", "--progress", "0", "--timeout", "180"], { stdio: "pipe", timeout: 200_000 });
    const db = path.join(dir, "rig.db");
    const topics = sql(db, "SELECT topic || '|' || sample_table FROM topics;").split("\n").map((l) => l.split("|"));
    const expected = new Map(topics.map(([t, table]) => [t, Number(sql(db, `SELECT count(*) FROM "${table}";`))]));
    const meas = new Map(sql(db, "SELECT seq || '|' || sample_time_ns || '|' || printf('%!.17g', q_m) || '|' || " +
      "printf('%!.17g', i_A) FROM eng_measurement WHERE actuator_id=0;").split("\n").map((l) => {
      const [seq, t, q, i] = l.split("|");
      return [seq, { t, q: Number(q), i: Number(i) }];
    }));
    assert.ok(meas.size > 400, `recorded ${meas.size} measurements`);

    for (const compression of ["zstd", "lz4", "none"]) {
      const file = path.join(dir, `rig-${compression}.mcap`);
      execFileSync(HASEL, ["export", db, "--format", "mcap", "--compression", compression, "-o", file], { stdio: "pipe" });
      const m = readMcap(file);
      assert.deepEqual([...m.compressions], [compression === "none" ? "" : compression], `${compression}: chunk compression`);
      for (const [topic, n] of expected) {
        if (n === 0) continue;
        assert.equal(m.perTopic.get(topic), n, `${compression}: messages on ${topic}`);
      }
      // Schemas: JSON Schema with every field of the recording's field table.
      for (const ch of m.channels.values()) {
        const schema = m.schemas.get(ch.schemaId);
        assert.equal(schema.encoding, "jsonschema");
        assert.equal(ch.messageEncoding, "json");
        const props = Object.keys(JSON.parse(new TextDecoder().decode(schema.data)).properties);
        const fields = sql(db, `SELECT name FROM fields WHERE topic='${ch.topic}' ORDER BY idx;`).split("\n");
        assert.deepEqual(props.sort(), fields.sort(), `schema of ${ch.topic}`);
      }
      // Values: each Measurement of actuator 0 equals its recorded row (JSON text, parsed).
      let checked = 0;
      for (const msg of m.messages) {
        if (msg.topic !== "hasel/eng/measurement") continue;
        const text = new TextDecoder().decode(msg.data);
        const j = JSON.parse(text);
        if (j.actuator_id !== 0) continue;
        const rec = meas.get(String(j.seq));
        assert.ok(rec, `seq ${j.seq} not recorded`);
        assert.equal(text.match(/"sample_time_ns":(\d+)/)[1], rec.t);
        // ===, not Object.is: SQLite stores -0.0 as 0.
        assert.ok(j.q_m === rec.q, `q_m at seq ${j.seq}: ${j.q_m} vs ${rec.q}`);
        assert.ok(j.i_A === rec.i, `i_A at seq ${j.seq}: ${j.i_A} vs ${rec.i}`);
        checked += 1;
      }
      assert.equal(checked, meas.size, `${compression}: measurements checked`);
      console.log(`mcap ${compression}: ${m.messages.length} messages on ${m.channels.size} channels, ` +
        `${readFileSync(file).length} bytes`);
    }
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});
