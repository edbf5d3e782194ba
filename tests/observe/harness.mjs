// What the Node.js tests of the observe tools share: the environment, a child `hasel` process
// with its output kept, polling, and read-only SQL on a recording.
import { spawn, execFileSync } from "node:child_process";

export const env = (k) => {
  const v = process.env[k];
  if (!v) throw new Error(`environment variable ${k} is not set`);
  return v;
};

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// Starts `hasel args...`; `exited` resolves with its status (128 when killed by a signal);
// `out` keeps its stdout and stderr.
export function start(args, name = args[0]) {
  const child = spawn(env("HASEL_CLI_EXE"), args, { stdio: ["ignore", "pipe", "pipe"] });
  const p = { child, out: "", status: null, name };
  child.stdout.on("data", (d) => { p.out += d; });
  child.stderr.on("data", (d) => { p.out += d; });
  p.exited = new Promise((resolve) => child.on("exit", (code) => {
    p.status = code ?? 128;
    resolve(p.status);
  }));
  return p;
}

// Polls `fn` every 50 ms until it returns a truthy value (returned), or throws naming `what`.
export async function until(what, fn, timeoutMs) {
  const end = Date.now() + timeoutMs;
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}`);
    await sleep(50);
  }
}

// The first http://127.0.0.1:PORT/ a process printed; rejects when it exits first.
export const urlOf = (p, timeoutMs = 30_000) => until(`the URL printed by ${p.name}`,
  () => (p.out.match(/http:\/\/127\.0\.0\.1:\d+\//) || [])[0]
    || (p.status !== null && Promise.reject(new Error(`${p.name} exited ${p.status}: ${p.out}`))), timeoutMs);

export const sql = (db, query) => execFileSync("sqlite3", ["-readonly", db, query], { encoding: "utf8" }).trim();
