// Bundles the dashboard page (web/dashboard/) with esbuild into one folder the server serves:
//   node web/build.mjs --node-modules <dir>/node_modules --out <dir>
// No CDN: uPlot and everything else come from the npm packages in --node-modules.
import { createRequire } from "node:module";
import { copyFileSync, mkdirSync } from "node:fs";
import path from "node:path";
import { fileURLToPath } from "node:url";

const args = process.argv.slice(2);
const opt = (name) => {
  const i = args.indexOf(name);
  if (i < 0 || i + 1 >= args.length) {
    console.error(`build.mjs: missing ${name} <dir>`);
    process.exit(2);
  }
  return path.resolve(args[i + 1]);
};
const nodeModules = opt("--node-modules");
const out = opt("--out");
const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(nodeModules, "noop.js"));
const esbuild = require("esbuild");

mkdirSync(out, { recursive: true });
await esbuild.build({
  entryPoints: [path.join(here, "dashboard", "main.js")],
  bundle: true,
  minify: true,
  sourcemap: false,
  format: "iife",
  target: ["chrome110"],
  outfile: path.join(out, "dashboard.js"),
  nodePaths: [nodeModules],
  logLevel: "warning",
});
copyFileSync(path.join(nodeModules, "uplot", "dist", "uPlot.min.css"), path.join(out, "uPlot.min.css"));
for (const f of ["index.html", "style.css"]) copyFileSync(path.join(here, "dashboard", f), path.join(out, f));
console.log(`build.mjs: dashboard bundled into ${out}`);
