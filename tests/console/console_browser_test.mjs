// guidelock-console in a real browser (Debian's chromium, headless, driven by puppeteer-core):
// guidelockd on the simulated backend, a read-only console and a console with commands, one
// page on each. Asserts what a commissioner relies on; with --bench, also measures the goals
// (sample-to-pixel latency, frames per second, the console's CPU, the daemon's loop with and
// without the console) and prints them as JSON.
//
// node console_browser_test.mjs GUIDELOCKD GUIDELOCKCTL CONSOLE WEB_DIR [--bench]
//   [--screenshot FILE.png]
// Exit 0: all passed; 1: a check failed (what and why on stderr).
import { spawn, execFile } from "node:child_process";
import { createRequire } from "node:module";
import { readFileSync } from "node:fs";
import path from "node:path";
import process from "node:process";

const [daemonBin, ctlBin, consoleBin, webDir, ...rest] = process.argv.slice(2);
const bench = rest.includes("--bench");
const shotAt = rest.indexOf("--screenshot");
const screenshot = shotAt >= 0 ? rest[shotAt + 1] : null;
const require = createRequire(path.resolve(webDir, "package.json"));
const puppeteer = require("puppeteer-core");

const cavity = `con${process.pid % 100000}`;
const children = [];
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
let failures = 0;

function log(...a) { console.error("console-test:", ...a); }
function check(ok, what) {
  if (ok) { log("ok:", what); } else { failures += 1; log("FAILED:", what); }
  return ok;
}

function start(bin, args) {
  const p = spawn(bin, args, { stdio: ["ignore", "pipe", "pipe"] });
  p.out = "";
  p.err = "";
  p.stdout.on("data", (d) => { p.out += d; });
  p.stderr.on("data", (d) => { p.err += d; });
  children.push(p);
  return p;
}

function ctl(...args) {
  return new Promise((resolve) => {
    execFile(ctlBin, ["--cavity", cavity, "--timeout", "10", ...args], (err, stdout, stderr) => {
      resolve({ code: err ? err.code : 0, stdout, stderr });
    });
  });
}

async function status() {
  const r = await ctl("status", "--json");
  try { return JSON.parse(r.stdout); } catch { return null; }
}

async function until(what, fn, timeoutMs) {
  const t0 = Date.now();
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() - t0 > timeoutMs) { check(false, `${what} within ${timeoutMs / 1000} s`); return null; }
    await sleep(100);
  }
}

async function consoleUrl(p) {
  const line = await until("the console's URL", () => {
    const m = p.out.match(/serving (http:\/\/\S+)/);
    return m ? m[1] : null;
  }, 15000);
  if (!line) throw new Error("console did not start: " + p.err);
  return line;
}

function cpuSeconds(pid) {
  const f = readFileSync(`/proc/${pid}/stat`, "utf8").split(") ")[1].split(" ");
  return (Number(f[11]) + Number(f[12])) / 100;  // utime + stime in clock ticks (USER_HZ 100)
}

const quantile = (xs, q) => {
  const s = [...xs].sort((a, b) => a - b);
  return s.length ? s[Math.min(s.length - 1, Math.floor(q * s.length))] : NaN;
};

async function loopFigures(seconds) {
  // The daemon's own view over `seconds`: latency percentiles and drop counters.
  const a = await status();
  await sleep(seconds * 1000);
  const b = await status();
  return {
    wake_latency_p99_us: b.loop.wake_latency_p99_us,
    wake_latency_max_us: b.loop.wake_latency_max_us,
    overruns: b.loop.overruns - a.loop.overruns,
    missed_blocks: b.loop.missed_blocks - a.loop.missed_blocks,
    telemetry_dropped: b.loop.telemetry_dropped - a.loop.telemetry_dropped,
  };
}

let browser = null;
const figures = {};
try {
  const daemon = start(daemonBin, ["--cavity", cavity, "--seed", "7"]);
  await until("guidelockd's first Status", async () => (await status()) !== null, 30000);
  if (bench) figures.loop_without_console = await loopFigures(10);

  // A second cavity without a daemon: a tile of its own, waiting.
  const viewer = start(consoleBin, ["--cavity", cavity, "--cavity", cavity + "b", "--listen", "127.0.0.1:0", "--max-pages", "3"]);
  const viewerUrl = await consoleUrl(viewer);
  browser = await puppeteer.launch({
    executablePath: "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"],
  });
  const page = await browser.newPage();
  const pageErrors = [];
  page.on("pageerror", (e) => pageErrors.push(e.message));
  await page.setViewport({ width: 1300, height: 1500 });
  await page.goto(viewerUrl);
  const stat = () => page.evaluate((c) => window.glConsole && window.glConsole.cavities[c], cavity);

  // The traces advance.
  const first = await until("the page's first traces", async () => (await stat())?.lastT, 15000);
  await sleep(2000);
  const second = (await stat())?.lastT;
  check(first && second && second - first > 0.5, `the traces advance (controller time ${first} s, then ${second} s 2 s later)`);
  const tiles = await page.$$eval(".tile", (t) => t.map((e) => [e.dataset.cavity, e.dataset.liveness]));
  check(tiles.length === 2 && tiles.some(([c, l]) => c === cavity + "b" && l === "waiting"),
    `one tile per followed cavity, the one without a daemon waiting (${JSON.stringify(tiles)})`);
  check((await page.$(`.tile[data-cavity="${cavity}"] [data-kind="arm"]`)) !== null &&
    (await page.$eval(`.tile[data-cavity="${cavity}"] .commands`, (e) => e.hidden)),
  "a read-only console shows no command buttons");

  // Armed from guidelockctl: the page shows the lock, the attempt and its point.
  const armed = await ctl("arm");
  check(armed.code === 0, "guidelockctl arm is accepted");
  await until("the page showing 'locked'", async () => (await stat())?.state === "locked", 60000);
  await until("a row in the attempts table", async () =>
    (await page.$$eval(`.tile[data-cavity="${cavity}"] .attempts tbody tr`, (r) => r.length)) > 0, 10000);
  await until("a point in the v_d scatter", async () => (await stat())?.points > 0, 10000);
  // One definition of the ratio achieved with the CLI's: |v_d / v2| (v2: the speed D is defined
  // on), under the same label.
  const header = await page.$eval(`.tile[data-cavity="${cavity}"] .attempts thead`, (e) => e.textContent);
  check(header.includes("|vd/v2|"), `the attempts table labels the ratio |vd/v2| as guidelockctl does (${header})`);
  const history = (await ctl("events", "--json")).stdout.split("\n").filter((l) => l).map((l) => JSON.parse(l));
  const rows = await page.$$eval(`.tile[data-cavity="${cavity}"] .attempts tbody tr`,
    (r) => r.map((tr) => [...tr.children].map((td) => td.textContent)));
  let compared = 0, agreeing = 0;
  for (const e of history) {
    if (e.attempt === 0 || e.vd_m_s === null || e.v2_m_s === null) continue;
    const row = rows.find((r) => Number(r[0]) === e.attempt);
    if (!row) continue;
    compared += 1;
    const want = Math.abs(e.vd_m_s / e.v2_m_s);  // the table shows two significant digits
    if (Math.abs(Number(row[row.length - 1]) - want) <= 0.051 * Math.max(want, 0.1)) agreeing += 1;
  }
  check(compared > 0 && agreeing === compared,
    `the table's |vd/v2| is the CLI's (${agreeing} of ${compared} attempts with a v_d agree)`);

  // Legible at a glance: every fact's label stands apart from its value; durations in their
  // unit; the transmission's scale from the dark level; the histogram labelled along its axes.
  const crowded = await page.$$eval(`.tile[data-cavity="${cavity}"] .facts div`, (rows) => rows
    .map((r) => ({ text: r.textContent, dt: r.firstChild.getBoundingClientRect(), dd: r.lastChild.getBoundingClientRect() }))
    .filter((r) => r.dd.top < r.dt.bottom - 1 && r.dd.left < r.dt.right + 4)
    .map((r) => r.text));
  check(crowded.length === 0, `no fact's label runs into its value (${crowded.join("; ")})`);
  const p99 = await page.$eval(`.tile[data-cavity="${cavity}"] .facts [data-key="p99"] dd`, (e) => e.textContent);
  check(/^[0-9.]+ (µs|ms|s) \/ [0-9.]+ (µs|ms|s)$/.test(p99) && !/e\+/.test(p99), `the wake latency reads in its unit (${p99})`);
  // The state legend is the console's vocabulary (/api/state, from interface/states.hpp), in
  // its order, each state with a colour of its own: the page keeps no list of its own.
  const vocabulary = await page.evaluate(async () => (await (await fetch("/api/state")).json()).states);
  const legend = await page.$$eval(`.tile[data-cavity="${cavity}"] .legend-states span`, (spans) =>
    spans.map((s) => [s.textContent, getComputedStyle(s).backgroundColor]));
  check(Array.isArray(vocabulary) && vocabulary.length >= 13 && vocabulary.includes("damping") &&
        JSON.stringify(legend.map((l) => l[0])) === JSON.stringify(vocabulary) &&
        new Set(legend.map((l) => l[1])).size === legend.length,
        `the state legend is the console's vocabulary with a colour each (${legend.map((l) => l[0]).join(", ")})`);
  const tr = (await stat())?.transRange;
  check(tr && tr[0] <= 0 && tr[1] > 1, `the transmission's scale starts at the dark level (${JSON.stringify(tr)})`);
  const ht = (await stat())?.histogramTicks;
  check(ht && ht.x >= 1 && ht.y >= 2, `the histogram is labelled along its axes (${JSON.stringify(ht)})`);
  // The locking attempt's full-rate snapshot, fetched by the console and drawn beside the traces.
  const snap = await until("the page showing the newest snapshot", async () => (await stat())?.snapshot, 20000);
  const snapText = await page.$eval(`.tile[data-cavity="${cavity}"] .snapshot`, (e) => (e.hidden ? "" : e.textContent));
  check(/-attempt-a\d+/.test(snap || "") && snapText.includes(snap) && !/could not be fetched/.test(snapText),
    `the newest snapshot is shown beside the traces (${snap}: ${snapText.slice(0, 120)})`);

  if (bench) {
    // The goals, with one page on 10 kHz telemetry.
    const f0 = await page.evaluate(() => window.glConsole.frames);
    const cpu0 = cpuSeconds(viewer.pid);
    const t0 = Date.now();
    figures.loop_with_console = await loopFigures(10);
    const dt = (Date.now() - t0) / 1000;
    const f1 = await page.evaluate(() => window.glConsole.frames);
    const lat = await page.evaluate(() => window.glConsole.latencies.slice(-400));
    figures.frames_per_s = (f1 - f0) / dt;
    figures.console_cpu_percent_of_one_core = (100 * (cpuSeconds(viewer.pid) - cpu0)) / dt;
    figures.newest_batch_write_to_frame_ms = { p50: quantile(lat, 0.5), p99: quantile(lat, 0.99), max: Math.max(...lat) };
    // The oldest sample of a batch is older than its write by at most the batch (100 samples at
    // 10 kHz) and the daemon's supervisor poll (5 ms) that publishes it.
    figures.sample_to_frame_upper_ms = { p50: quantile(lat, 0.5) + 15, p99: quantile(lat, 0.99) + 15 };
  }

  // Bad input closes that page's socket only; too many pages are refused with a reason.
  const abuse = await page.evaluate(async (host) => {
    const closeOf = (send) => new Promise((resolve) => {
      const ws = new WebSocket(`ws://${host}/ws`);
      ws.onopen = () => send(ws);
      ws.onclose = (e) => resolve({ code: e.code, reason: e.reason });
      setTimeout(() => resolve({ code: "open" }), 5000);
    });
    const big = await closeOf((ws) => ws.send("x".repeat(100000)));
    const bad = await closeOf((ws) => ws.send('{"type":"view","span_s":"all"}'));
    const open = [];
    for (let i = 0; i < 3; i++) {
      open.push(await new Promise((resolve) => {
        const ws = new WebSocket(`ws://${host}/ws`);
        ws.onopen = () => resolve({ ws, ok: true });
        ws.onerror = () => resolve({ ws, ok: false });
      }));
    }
    const refused = open.filter((o) => !o.ok).length;
    open.forEach((o) => o.ws.close());
    return { big, bad, refused };
  }, new URL(viewerUrl).host);
  // 1009 (too big), or 1006 when the console's close overtook the rest of the frame in flight.
  check(abuse.big.code === 1009 || abuse.big.code === 1006, `an oversized frame closes that socket (close code ${abuse.big.code})`);
  check(abuse.bad.code === 1008 && /span_s/.test(abuse.bad.reason), `a malformed message closes that socket and says why (${abuse.bad.code} "${abuse.bad.reason}")`);
  check(viewer.exitCode === null, "the console is still running after the bad frames");
  check(abuse.refused >= 1, `pages beyond --max-pages are refused (${abuse.refused} of 3 extra refused)`);
  const afterAbuse = (await stat())?.lastT;
  await until("the page still updating after all that", async () => (await stat())?.lastT > afterAbuse, 5000);
  const notFound = await fetch(new URL("/nowhere", viewerUrl));
  check(notFound.status === 404, `an unknown path is 404 (${notFound.status})`);
  const readOnly = await fetch(new URL("/api/command", viewerUrl), {
    method: "POST", headers: { "Content-Type": "application/json", Origin: new URL(viewerUrl).origin },
    body: JSON.stringify({ cavity, kind: "disarm" }),
  });
  check(readOnly.status === 403, `a read-only console refuses commands (${readOnly.status})`);

  // A console with commands: the arm button locks the cavity; requests without the token or
  // from another origin are refused and change nothing.
  const disarmed = await ctl("disarm");
  check(disarmed.code === 0, "guidelockctl disarm");
  const operator = start(consoleBin, ["--cavity", cavity, "--listen", "127.0.0.1:0", "--allow-commands"]);
  const tokenUrl = (await until("the token URL", () => operator.out.match(/serving (http:\/\/\S+\?token=\w+)/)?.[1], 15000));
  const opPage = await browser.newPage();
  opPage.on("pageerror", (e) => pageErrors.push(e.message));
  await opPage.setViewport({ width: 1300, height: 1500 });
  await opPage.goto(tokenUrl);
  const opStat = () => opPage.evaluate((c) => window.glConsole && window.glConsole.cavities[c], cavity);
  await until("the operator page's idle state", async () => (await opStat())?.state === "idle", 15000);
  const before = await status();
  const origin = new URL(tokenUrl).origin;
  const token = new URL(tokenUrl).searchParams.get("token");
  const post = (headers, body) => fetch(new URL("/api/command", tokenUrl), {
    method: "POST", headers: { "Content-Type": "application/json", ...headers }, body: JSON.stringify(body),
  });
  const noToken = await post({ Origin: origin }, { cavity, kind: "arm" });
  check(noToken.status === 403, `a request without the token is refused (${noToken.status}: ${(await noToken.json()).reason})`);
  const otherOrigin = await post({ Origin: "http://evil.example", "X-Guidelock-Token": token }, { cavity, kind: "arm" });
  check(otherOrigin.status === 403, `a request from another origin is refused (${otherOrigin.status})`);
  const badKind = await post({ Origin: origin, "X-Guidelock-Token": token }, { cavity, kind: "format" });
  check(badKind.status === 400, `an unknown command is a 400 naming the valid ones (${(await badKind.json()).reason})`);
  await sleep(500);
  const unchanged = await status();
  check(unchanged.state === "idle" && unchanged.attempts === before.attempts && !unchanged.armed,
    `the refused requests changed nothing (state ${unchanged.state}, attempts ${before.attempts} -> ${unchanged.attempts})`);
  await opPage.select(`.tile[data-cavity="${cavity}"] .strategy`, "model");
  await opPage.click(`.tile[data-cavity="${cavity}"] [data-kind="arm"]`);
  await until("the arm button's ack", async () =>
    /arm: (completed|accepted)/.test(await opPage.$eval(`.tile[data-cavity="${cavity}"] .ack`, (e) => e.textContent)), 15000);
  await until("the arm button locking the cavity", async () => (await status())?.locked === true, 60000);
  await until("the operator page showing 'locked'", async () => (await opStat())?.state === "locked", 10000);
  if (screenshot) {
    await sleep(1500);
    await opPage.setViewport({ width: 1300, height: 1150 });
    await sleep(300);
    await opPage.screenshot({ path: screenshot, fullPage: false });
    log("screenshot:", screenshot);
  }

  // A killed daemon is shown as gone within 2 s.
  await until("the page seeing the daemon alive", async () => (await stat())?.liveness === "alive", 5000);
  daemon.kill("SIGKILL");
  const killed = Date.now();
  const gone = await until("the page showing the daemon gone", async () => (await stat())?.liveness === "gone", 5000);
  // When the page itself showed it (its clock is this host's), not when this script looked.
  const goneAfter = ((await stat())?.livenessSince - killed) / 1000;
  check(gone && goneAfter < 2.0, `a killed daemon is shown gone after ${goneAfter.toFixed(2)} s (< 2 s)`);
  figures.killed_daemon_shown_gone_s = goneAfter;

  // The daemon started again: its attempts (numbered from 1 again) come after a line that says
  // so, and the histogram and scatter describe the new run alone.
  const again = start(daemonBin, ["--cavity", cavity, "--seed", "8"]);
  await until("the restarted daemon's Status", async () => (await status()) !== null, 30000);
  check((await ctl("arm")).code === 0, "the restarted daemon is armed");
  const sep = await until("a line between the runs in the attempts table", async () =>
    page.$eval(`.tile[data-cavity="${cavity}"] .attempts tbody`, (b) => {
      const rows = [...b.children];
      const at = rows.findIndex((r) => r.classList.contains("run"));
      return at > 0 ? rows[at].textContent : null;  // newer rows above it
    }).catch(() => null), 60000);
  check(sep && /restarted/.test(sep), `the runs are kept apart in the table (${sep})`);
  again.kill("SIGTERM");
  check(pageErrors.length === 0, `no script error on the pages (${pageErrors.join("; ")})`);
} catch (e) {
  failures += 1;
  log("FAILED:", e.stack || e);
} finally {
  if (browser) await browser.close();
  for (const c of children) if (c.exitCode === null) c.kill("SIGTERM");
}
if (bench) console.log(JSON.stringify(figures, null, 2));
log(failures === 0 ? "all passed" : `${failures} failed`);
process.exit(failures === 0 ? 0 : 1);
