// guidelock-console's page: one tile per cavity, fed by the console's WebSocket (/ws). The
// messages are described in clients/console/views.hpp. Plain JS and uPlot, nothing fetched
// from anywhere but the console.
"use strict";

// The controller's states by index (Telemetry's state octet), as the console sends them in
// /api/state from the interface's vocabulary (interface/states.hpp); the page keeps no list.
let STATES = [];
const STATE_COLOURS = {
  idle: "#9e9e9e", armed: "#1e88e5", first_passage: "#fb8c00", returning: "#f4511e",
  pulse1: "#e53935", pulse2: "#8e24aa", coasting: "#6d4c41", catching: "#fdd835",
  locked: "#2e7d32", lost: "#b71c1c", resting: "#81c784", fault: "#d50000", damping: "#5e35b1",
};
const stateColour = (name) => STATE_COLOURS[name] || "#607d8b";  // a state newer than the page
const CHANNELS = [
  { key: "pdh", label: "PDH [V]", colour: "#1565c0", minSpan: 0.02 },
  { key: "trans", label: "trans. [V]", colour: "#2e7d32", minSpan: 1, fromZero: true },
  { key: "out", label: "output [V]", colour: "#c62828", minSpan: 0.2 },
];

const params = new URLSearchParams(location.search);
const token = params.get("token") || "";
const tiles = new Map();  // cavity name -> tile
let spanS = Number(document.getElementById("span").value);
let paused = false;
let zoomed = false;
let socket = null;
let lastMessage = 0;
let allowCommands = false;
let rangeId = 0;

// What the browser test and anyone curious can read: frames drawn, the latency from the
// daemon's write of the newest batch to its frame on screen, and each tile's counts.
const stats = { ticks: 0, frames: 0, latencies: [], cavities: {} };
window.glConsole = stats;

function fmt(v, digits = 3) {
  if (v === null || v === undefined || Number.isNaN(v)) return "-";
  if (typeof v !== "number") return String(v);
  return Math.abs(v) >= 1e5 || (Math.abs(v) < 1e-3 && v !== 0) ? v.toExponential(2) : v.toPrecision(digits);
}
// A duration given in microseconds, in the unit that reads best: "35 µs", "12.3 ms", "10.2 s"
// (a stall of ten seconds is not "1.02e+7 µs").
function duration(us) {
  if (us === null || us === undefined || Number.isNaN(us)) return "-";
  // (The unit from the value as shown: 999.7 µs reads "1.00 ms", not "1.00e+3 µs".)
  if (Math.abs(us) < 999.5) return `${fmt(us, 3)} µs`;
  if (Math.abs(us) < 999.5e3) return `${fmt(us / 1e3, 3)} ms`;
  return `${fmt(us / 1e6, 3)} s`;
}
// The y range of a trace: never narrower than the channel's smallest span, so that a flat
// signal (an output held at zero) gets a scale with ticks, and the transmission always from the
// dark level (0) up, so that a held lock reads as a flat line and not as its last ADC bits.
function yRange(ch) {
  return (u, lo, hi) => {
    if (lo === null || hi === null || !Number.isFinite(lo) || !Number.isFinite(hi)) return [-1, 1];
    if (ch.fromZero) { lo = Math.min(lo, 0); hi = Math.max(hi, lo + ch.minSpan); return [lo, hi + 0.05 * (hi - lo)]; }
    const mid = (lo + hi) / 2, half = Math.max((hi - lo) / 2 * 1.1, ch.minSpan / 2);
    return [mid - half, mid + half];
  };
}
const um = (v) => (v === null || v === undefined ? null : v * 1e6);
const ms = (v) => (v === null || v === undefined ? null : v * 1e3);

function plotWidth() {
  return Math.max(300, Math.min(2400, document.getElementById("cavities").clientWidth - 40));
}

function makeChart(parent, ch, tile, withBand) {
  const opts = {
    width: plotWidth(),
    height: 150,
    legend: { show: false },
    cursor: { sync: { key: "gl-" + tile.name }, drag: { x: true, y: false } },
    scales: { x: { time: false }, y: { range: yRange(ch) } },
    // The y label has a gutter of its own beside the ticks (it was clipped: "output [V").
    axes: [{ label: "controller time [s]", size: 36 }, { label: ch.label, size: 62, labelSize: 22, labelGap: 2, space: 18 }],
    series: [
      { label: "t [s]", value: (u, v) => (v === null ? "-" : v.toFixed(6)) },
      { label: "max", stroke: ch.colour, width: 1, points: { show: false } },
      { label: "min", stroke: ch.colour, width: 1, points: { show: false } },
    ],
    bands: [{ series: [1, 2], fill: ch.colour + "55" }],
    hooks: {
      setSelect: [(u) => {
        if (u.select.width < 3) return;
        const t0 = u.posToVal(u.select.left, "x");
        const t1 = u.posToVal(u.select.left + u.select.width, "x");
        u.setSelect({ left: 0, width: 0, top: 0, height: 0 }, false);
        if (Number.isFinite(t0) && Number.isFinite(t1) && t1 > t0) requestRange(tile, t0, t1);
      }],
      draw: withBand ? [(u) => drawStateBand(u, tile)] : [],
    },
  };
  return new uPlot(opts, [[], [], []], parent);
}

// The controller's state as a coloured band along the top of the PDH plot.
function drawStateBand(u, tile) {
  const d = tile.shown;
  if (!d || d.t.length === 0) return;
  const ctx = u.ctx;
  const top = u.bbox.top;
  const h = Math.max(6, Math.round(8 * devicePixelRatio));
  const right = u.bbox.left + u.bbox.width;
  ctx.save();
  for (let i = 0; i < d.t.length; i++) {
    const x0 = Math.max(u.bbox.left, u.valToPos(d.t[i], "x", true));
    const x1 = i + 1 < d.t.length ? u.valToPos(d.t[i + 1], "x", true) : right;
    if (x1 < u.bbox.left || x0 > right) continue;
    ctx.fillStyle = stateColour(STATES[d.state[i]]);
    ctx.fillRect(x0, top, Math.max(1, Math.min(x1, right) - x0), h);
  }
  ctx.restore();
}

function emptyTrace() {
  return { t: [], pdh_min: [], pdh_max: [], trans_min: [], trans_max: [], out_min: [], out_max: [], state: [] };
}
const TRACE_KEYS = Object.keys(emptyTrace());

function tileFor(name) {
  if (tiles.has(name)) return tiles.get(name);
  document.getElementById("none")?.remove();
  const node = document.getElementById("tile").content.firstElementChild.cloneNode(true);
  node.dataset.cavity = name;
  document.getElementById("cavities").appendChild(node);
  const tile = {
    name, node, trace: emptyTrace(), shown: null, dirty: false, events: [], status: null,
    newestWritten: 0, lastLock: 0, sinceLock: 0, histogram: new Map(), points: [],
  };
  node.querySelector(".name").textContent = name;
  const legend = document.createElement("div");
  legend.className = "legend-states";
  STATES.forEach((s) => {
    const span = document.createElement("span");
    span.style.background = stateColour(s);
    span.textContent = s;
    legend.appendChild(span);
  });
  const traces = node.querySelector(".traces");
  traces.appendChild(legend);
  tile.charts = CHANNELS.map((ch, i) => makeChart(traces, ch, tile, i === 0));
  if (allowCommands) setUpCommands(tile);
  tiles.set(name, tile);
  drawHistogram(tile);
  drawScatter(tile);
  stats.cavities[name] = { rows: 0, points: 0, liveness: "waiting", state: "", frames: 0, lastT: null };
  return tile;
}

function setUpCommands(tile) {
  const box = tile.node.querySelector(".commands");
  box.hidden = false;
  box.querySelectorAll("button").forEach((b) => {
    b.addEventListener("click", () => sendCommand(tile, b.dataset.kind));
  });
}

async function sendCommand(tile, kind) {
  const box = tile.node.querySelector(".commands");
  const body = { cavity: tile.name, kind };
  if (kind === "arm") {
    body.strategy = box.querySelector(".strategy").value;
    body.mode = box.querySelector(".cmode").value;
    const r = box.querySelector(".ratio").value;
    if (r !== "") body.ratio = Number(r);
  }
  const ack = box.querySelector(".ack");
  ack.className = "ack";
  ack.textContent = kind + ": sent";
  try {
    const res = await fetch("/api/command", {
      method: "POST",
      headers: { "Content-Type": "application/json", "X-Guidelock-Token": token },
      body: JSON.stringify(body),
    });
    const answer = await res.json();
    showAck(tile, answer);
  } catch (e) {
    ack.className = "ack error";
    ack.textContent = kind + ": " + e;
  }
}

function showAck(tile, a) {
  const ack = tile.node.querySelector(".ack");
  ack.className = "ack " + (a.result || "");
  ack.textContent = `${a.kind || "command"}: ${a.result}${a.reason ? " (" + a.reason + ")" : ""}` +
    (a.state ? `, state ${a.state}` : "");
}

function fact(dl, key, label, value, cls) {
  let row = dl.querySelector(`[data-key="${key}"]`);
  if (!row) {
    row = document.createElement("div");
    row.dataset.key = key;
    row.innerHTML = "<dt></dt><dd></dd>";
    row.firstChild.textContent = label;
    dl.appendChild(row);
  }
  row.lastChild.textContent = value;
  row.lastChild.className = cls || "";
}

function showStatus(tile, s) {
  tile.status = s;
  const n = tile.node;
  const st = n.querySelector(".badge.state");
  st.textContent = s.state;
  st.style.background = STATES.includes(s.state) ? stateColour(s.state) : "#ccd";
  st.style.color = "#fff";
  n.dataset.state = s.state;
  n.querySelector(".summary").textContent =
    `${s.strategy}, D = ${fmt(s.ratio, 2)}, ${s.mode}${s.armed ? ", armed" : ""}${s.locked ? ", LOCKED" : ""}`;
  const dl = n.querySelector(".facts");
  const aborts = Object.entries(s.aborts || {}).filter(([, v]) => v > 0).map(([k, v]) => `${k} ${v}`).join(", ");
  fact(dl, "attempts", "attempts", s.attempts);
  fact(dl, "locks", "locks", s.locks);
  fact(dl, "losses", "lock losses", s.lock_losses);
  fact(dl, "decel", "decel trials", s.decel_trials);
  fact(dl, "faults", "faults", s.faults);
  fact(dl, "aborts", "aborts", aborts || "none");
  fact(dl, "p99", "wake latency p99/max", s.loop.wake_latency_p99_us === null ? "not measured (paced by the device)" :
    `${duration(s.loop.wake_latency_p99_us)} / ${duration(s.loop.wake_latency_max_us)}`);
  fact(dl, "exec", "work per block p99", duration(s.loop.exec_time_p99_us));
  fact(dl, "overruns", "overruns / missed", `${s.loop.overruns} / ${s.loop.missed_blocks}`);
  fact(dl, "tdrop", "telemetry dropped", s.loop.telemetry_dropped);
  fact(dl, "backend", "backend", `${s.backend.name}: ${s.backend.health}`, s.backend.ok ? "" : "bad");
  fact(dl, "rev", "parameter revision", s.param_revision);
  fact(dl, "uptime", "uptime", `${fmt(s.uptime_s, 4)} s`);
  fact(dl, "version", "guidelockd", s.version);
  // The detectors' scale as the controller tracks it (docs/method.md, Section 13).
  const t = s.tracked || {};
  if (t.tracking) {
    const pct = (d) => (d === null || d === undefined) ? "-" : `${d >= 0 ? "+" : ""}${fmt(100 * d, 3)} %`;
    const tm = t.trans_max_V || {}, h = t.pdh_gain_V_per_m || {}, line = t.line || {};
    fact(dl, "tmax", "T_max tracked", `${fmt(tm.value, 4)} V (${pct(tm.drift)} from configured, ${tm.source})`,
      Math.abs(tm.drift || 0) > 0.25 ? "bad" : "");
    fact(dl, "hgain", "H tracked", `${fmt(h.value, 4)} V/m (${pct(h.drift)}, ${h.source})`,
      Math.abs(h.drift || 0) > 0.25 ? "bad" : "");
    fact(dl, "offsets", "offsets T / PDH",
      `${fmt((t.trans_offset_V || {}).value, 3)} / ${fmt((t.pdh_offset_V || {}).value, 3)} V`);
    fact(dl, "loopgain", "loop gain at line",
      line.loop_gain === null || line.loop_gain === undefined ? "-" : `${fmt(line.loop_gain, 3)} at ${fmt(line.hz, 3)} Hz`);
    fact(dl, "scalewarn", "scale warning", t.warning || "none", t.warning ? "bad" : "");
  } else {
    fact(dl, "tmax", "T_max tracked", "not tracked (track_scale false)");
  }
  tile.fault = s.safe_state || s.state === "fault" ? s.fault : null;
  stats.cavities[tile.name].state = s.state;
}

function showLiveness(tile, c) {
  const n = tile.node;
  const live = n.querySelector(".badge.liveness");
  live.textContent = c.liveness === "alive" ? "alive" :
    c.liveness === "gone" ? `GONE (no status for ${fmt(c.status_age_s, 2)} s)` :
      c.liveness === "stalled" ? "STALLED" : c.liveness;
  live.className = "badge liveness " + c.liveness;
  n.dataset.liveness = c.liveness;
  n.classList.toggle("gone", c.liveness === "gone");
  n.classList.toggle("stalled", c.liveness === "stalled");
  n.classList.toggle("fault", !!tile.fault);
  const banner = n.querySelector(".banner");
  let text = null, cls = "banner";
  if (c.liveness === "gone") text = `guidelockd for ${tile.name} is gone: no Status for ${fmt(c.status_age_s, 2)} s`;
  else if (c.liveness === "stalled") { text = "RT loop stalled: telemetry stopped"; cls += " stalled"; }
  else if (tile.fault) text = `FAULT: ${tile.fault} (output held at zero; reset to leave)`;
  banner.hidden = text === null;
  if (text !== null) banner.textContent = text;
  banner.className = cls;
  if (stats.cavities[tile.name].liveness !== c.liveness) stats.cavities[tile.name].livenessSince = Date.now();
  stats.cavities[tile.name].liveness = c.liveness;
}

function resetAttempts(tile) {
  tile.node.querySelector(".attempts tbody").replaceChildren();
  tile.histogram = new Map();
  tile.points = [];
  tile.sinceLock = 0;
  tile.boot = null;
  stats.cavities[tile.name].rows = 0;
  stats.cavities[tile.name].points = 0;
  drawHistogram(tile);
  drawScatter(tile);
}

function addEvents(tile, events) {
  const body = tile.node.querySelector(".attempts tbody");
  for (const e of events) {
    if (e.attempt === 0) continue;  // a declined passage: no attempt
    const tr = document.createElement("tr");
    tr.className = e.outcome;
    // The ratio achieved on the speed D is defined on: |v_d / v0| with v0 the velocity at the
    // second passage, from which the pulses were planned (docs/method.md, Section 5), as
    // `guidelockctl events` prints it.
    const achieved = e.vd_m_s !== null && e.v2_m_s ? Math.abs(e.vd_m_s / e.v2_m_s) : null;
    const cells = [e.attempt, e.strategy, e.outcome, e.reason === "none" ? "" : e.reason, fmt(e.ratio, 2),
      fmt(um(e.v1_m_s)), fmt(um(e.v2_m_s)), fmt(um(e.a0_m_s2)), fmt(ms(e.tau1_s)), fmt(ms(e.tau2_s)),
      fmt(ms(e.tau3_s)), fmt(um(e.vd_m_s)), fmt(achieved, 2)];
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    if (e.boot !== tile.boot) {
      // A new daemon run: its attempt numbers start again, so the table gets a line between the
      // runs, and the histogram and scatter start afresh (they describe one run).
      if (tile.boot !== null) {
        const sep = document.createElement("tr");
        sep.className = "run";
        const td = document.createElement("td");
        td.colSpan = 13;
        td.textContent = `guidelockd restarted: run ${(e.boot || "").slice(0, 8)} (attempts below are the earlier run's)`;
        sep.appendChild(td);
        body.insertBefore(sep, body.firstChild);
        tile.histogram = new Map();
        tile.points = [];
      }
      tile.boot = e.boot;
      tile.sinceLock = 0;
    }
    body.insertBefore(tr, body.firstChild);
    while (body.children.length > 200) body.removeChild(body.lastChild);
    if (e.mode === "lock") {
      tile.sinceLock += 1;
      if (e.outcome === "locked") {
        tile.histogram.set(tile.sinceLock, (tile.histogram.get(tile.sinceLock) || 0) + 1);
        tile.sinceLock = 0;
      }
    }
    if (e.vd_m_s !== null && e.v2_m_s !== null) {
      tile.points.push({ v0: Math.abs(e.v2_m_s) * 1e6, vd: e.vd_m_s * 1e6, ok: e.outcome === "locked" || e.outcome === "decel_measured" });
      if (tile.points.length > 2000) tile.points.shift();
    }
    stats.cavities[tile.name].rows += 1;
  }
  stats.cavities[tile.name].points = tile.points.length;
  drawHistogram(tile);
  drawScatter(tile);
}

function axesBox(ctx, w, h) {
  ctx.clearRect(0, 0, w, h);
  ctx.strokeStyle = "#889";
  ctx.strokeRect(44.5, 8.5, w - 56, h - 38);
  ctx.fillStyle = "#334";
  ctx.font = "11px system-ui";
  return { x0: 44, y0: 8, w: w - 56, h: h - 38 };
}

// Round tick values over [lo, hi], about `n` of them (1, 2 or 5 times a power of ten apart).
function ticks(lo, hi, n) {
  const span = hi - lo;
  if (!(span > 0)) return [lo];
  const raw = span / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * p).find((st) => st >= raw);
  // Each tick from its index (a running sum drifts: 0.2 added ten times is 1.9999999999999998),
  // rounded to the step's digits.
  const out = [], first = Math.ceil(lo / step - 1e-9), digits = Math.max(0, -Math.floor(Math.log10(step)));
  for (let i = first; i * step <= hi + 1e-9 * span; i++) out.push(Number((i * step).toFixed(digits)));
  return out;
}

// A tick mark and its label on the bottom (x) or left (y) axis of a box.
function tickX(ctx, b, x, text) {
  ctx.fillRect(x, b.y0 + b.h, 1, 4);
  ctx.fillText(text, x - ctx.measureText(text).width / 2, b.y0 + b.h + 13);
}
function tickY(ctx, b, y, text) {
  ctx.fillRect(b.x0 - 4, y, 4, 1);
  ctx.fillText(text, b.x0 - 6 - ctx.measureText(text).width, y + 4);
}

function drawHistogram(tile) {
  const c = tile.node.querySelector(".histogram");
  const ctx = c.getContext("2d");
  const b = axesBox(ctx, c.width, c.height);
  const keys = [...tile.histogram.keys()];
  if (keys.length === 0) { ctx.fillText("no lock yet", b.x0 + 10, b.y0 + 20); return; }
  const maxK = Math.max(...keys), maxN = Math.max(...tile.histogram.values());
  const bw = b.w / maxK;
  ctx.fillStyle = "#1e88e5";
  for (const [k, n] of tile.histogram) {
    const bh = (n / maxN) * (b.h - 4);
    ctx.fillRect(b.x0 + (k - 1) * bw + 1, b.y0 + b.h - bh, Math.max(1, bw - 2), bh);
  }
  ctx.fillStyle = "#334";
  // Ticks along both axes: the attempts (whole numbers, at the bars' centres) and the counts.
  for (const k of ticks(1, maxK, 6).filter((v) => Number.isInteger(v) && v >= 1)) tickX(ctx, b, b.x0 + (k - 0.5) * bw, String(k));
  for (const n of ticks(0, maxN, 4).filter((v) => Number.isInteger(v))) tickY(ctx, b, b.y0 + b.h - (n / maxN) * (b.h - 4), String(n));
  stats.cavities[tile.name].histogramTicks = { x: ticks(1, maxK, 6).length, y: ticks(0, maxN, 4).length };
  ctx.fillText("attempts until a lock (locks per count)", b.x0 + b.w / 2 - 95, b.y0 + b.h + 26);
}

function drawScatter(tile) {
  const c = tile.node.querySelector(".scatter");
  const ctx = c.getContext("2d");
  const b = axesBox(ctx, c.width, c.height);
  if (tile.points.length === 0) { ctx.fillText("no attempt yet", b.x0 + 10, b.y0 + 20); return; }
  const maxV0 = Math.max(...tile.points.map((p) => p.v0)) * 1.05 || 1;
  const vds = tile.points.map((p) => p.vd);
  const lo = Math.min(0, ...vds), hi = Math.max(0, ...vds);
  const span = hi - lo || 1;
  const y = (v) => b.y0 + b.h - ((v - lo) / span) * b.h;
  ctx.strokeStyle = "#ccd";
  ctx.beginPath(); ctx.moveTo(b.x0, y(0)); ctx.lineTo(b.x0 + b.w, y(0)); ctx.stroke();
  for (const p of tile.points) {
    ctx.fillStyle = p.ok ? "#2e7d32" : "#c62828";
    ctx.fillRect(b.x0 + (p.v0 / maxV0) * b.w - 2, y(p.vd) - 2, 4, 4);
  }
  ctx.fillStyle = "#334";
  for (const v of ticks(lo, hi, 4)) tickY(ctx, b, y(v), fmt(v, 2));
  for (const v of ticks(0, maxV0, 5)) tickX(ctx, b, b.x0 + (v / maxV0) * b.w, fmt(v, 2));
  ctx.fillText("|v2| [µm/s] (second passage); up: v_d [µm/s]", b.x0 + b.w / 2 - 110, b.y0 + b.h + 26);
}

function appendTrace(tile, tr) {
  if (tr.reset) tile.trace = emptyTrace();
  for (const k of TRACE_KEYS) {
    const src = tr[k];
    const dst = tile.trace[k];
    for (let i = 0; i < src.length; i++) dst.push(src[i]);
  }
  // Keep the span (and a little) only.
  const t = tile.trace.t;
  if (t.length > 0) {
    const cut = t[t.length - 1] - spanS * 1.05;
    let n = 0;
    while (n < t.length && t[n] < cut) n++;
    if (n > 0) for (const k of TRACE_KEYS) tile.trace[k].splice(0, n);
  }
  if (tr.t.length > 0) tile.dirty = true;
}

function onTick(m) {
  stats.ticks += 1;
  for (const c of m.cavities) {
    const tile = tileFor(c.name);
    if (c.status) showStatus(tile, c.status);
    showLiveness(tile, c);
    if (c.events) addEvents(tile, c.events);
    if (c.trace) appendTrace(tile, c.trace);
    if (c.snapshot) showSnapshot(tile, c.snapshot);
    if (c.written_ms > tile.newestWritten && c.trace && c.trace.t.length > 0) {
      tile.newestWritten = c.written_ms;
    }
  }
  document.getElementById("mode").textContent = m.refused ? `${m.refused} more cavities not followed (--max-cavities)` : "";
}

function render() {
  requestAnimationFrame(render);
  if (Date.now() - lastMessage > 1000 && socket && socket.readyState === WebSocket.OPEN) {
    setLink("stalled", "console silent for " + ((Date.now() - lastMessage) / 1000).toFixed(1) + " s");
  }
  if (paused) return;
  for (const tile of tiles.values()) {
    if (!tile.dirty) continue;
    tile.dirty = false;
    show(tile, tile.trace);
    const t = tile.trace.t;
    if (t.length > 0) {
      const hi = t[t.length - 1];
      for (const ch of tile.charts) ch.setScale("x", { min: hi - spanS, max: hi });
      stats.cavities[tile.name].lastT = hi;
      stats.cavities[tile.name].transRange = [tile.charts[1].scales.y.min, tile.charts[1].scales.y.max];
    }
    stats.frames += 1;
    stats.cavities[tile.name].frames += 1;
    if (tile.newestWritten > 0) {
      stats.latencies.push(Date.now() - tile.newestWritten);
      if (stats.latencies.length > 2000) stats.latencies.shift();
    }
  }
}

function show(tile, d) {
  tile.shown = d;
  CHANNELS.forEach((ch, i) => {
    tile.charts[i].setData([d.t, d[ch.key + "_max"], d[ch.key + "_min"]], false);
  });
}

// The newest full-rate snapshot (a tick's "snapshot"): the three channels as min/max bands
// against the time from the event, the controller's marks as vertical lines.
const MARKS = [
  { key: "force_edge", colour: "#d62728", dash: [] },
  { key: "crossing", colour: "#1f77b4", dash: [4, 3] },
  { key: "servo_on", colour: "#2ca02c", dash: [] },
  { key: "record", colour: "#000000", dash: [2, 3] },
];

function drawMarks(u, snap) {
  const ctx = u.ctx;
  ctx.save();
  ctx.lineWidth = Math.max(1, devicePixelRatio);
  for (const m of MARKS) {
    ctx.strokeStyle = m.colour;
    ctx.setLineDash(m.dash.map((d) => d * devicePixelRatio));
    for (const t of snap.marks[m.key] || []) {
      const x = u.valToPos(t, "x", true);
      if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) continue;
      ctx.beginPath();
      ctx.moveTo(x, u.bbox.top);
      ctx.lineTo(x, u.bbox.top + u.bbox.height);
      ctx.stroke();
    }
  }
  ctx.restore();
}

function showSnapshot(tile, snap) {
  const box = tile.node.querySelector(".snapshot");
  box.hidden = false;
  box.querySelector(".snapid").textContent = snap.id;
  const note = box.querySelector(".snapnote");
  stats.cavities[tile.name].snapshot = snap.id;
  if (snap.error) {
    note.textContent = "could not be fetched: " + snap.error;
    note.classList.add("error");
    return;
  }
  note.classList.remove("error");
  const r = snap.record;
  note.textContent = `${snap.trigger}: ${snap.note} | ${snap.samples} samples at ${fmt(snap.rate_hz / 1e3, 3)} kHz` +
    (r ? ` | v1 ${fmt(um(r.v1_m_s))} v2 ${fmt(um(r.v2_m_s))} um/s, tau1 ${fmt(ms(r.tau1_s))} tau2 ${fmt(ms(r.tau2_s))} tau3 ${fmt(ms(r.tau3_s))} ms, vd ${fmt(um(r.vd_m_s))} um/s` : "") +
    " | red: force edges, blue: PDH crossings, green: servo on, black: attempt end";
  const plots = box.querySelector(".snapplots");
  tile.snap = snap;
  if (!tile.snapCharts) {
    tile.snapCharts = CHANNELS.map((ch) => new uPlot({
      width: plotWidth(),
      height: 130,
      legend: { show: false },
      cursor: { sync: { key: "gl-snap-" + tile.name } },
      scales: { x: { time: false }, y: { range: yRange(ch) } },
      axes: [{ label: "time from the event [ms]", size: 36 }, { label: ch.label, size: 62, labelSize: 22, labelGap: 2, space: 18 }],
      series: [
        { label: "t [ms]" },
        { label: "max", stroke: ch.colour, width: 1, points: { show: false } },
        { label: "min", stroke: ch.colour, width: 1, points: { show: false } },
      ],
      bands: [{ series: [1, 2], fill: ch.colour + "55" }],
      hooks: { draw: [(u) => { if (tile.snap && !tile.snap.error) drawMarks(u, tile.snap); }] },
    }, [[], [], []], plots));
  }
  CHANNELS.forEach((ch, i) => {
    tile.snapCharts[i].setData([snap.t_ms, snap[ch.key + "_max"], snap[ch.key + "_min"]]);
  });
}

function requestRange(tile, t0, t1) {
  if (!socket || socket.readyState !== WebSocket.OPEN) return;
  setPaused(true);
  zoomed = true;
  document.getElementById("live").hidden = false;
  rangeId += 1;
  socket.send(JSON.stringify({ type: "range", id: rangeId, cavity: tile.name, t0_s: t0, t1_s: t1, width_px: plotWidth() }));
}

function onRange(m) {
  if (!zoomed || m.error || m.id !== rangeId) return;
  const tile = tiles.get(m.cavity);
  if (!tile) return;
  show(tile, m);
  for (const ch of tile.charts) ch.setScale("x", { min: m.t0_s, max: m.t1_s });
}

function copyTrace(d) {
  const c = {};
  for (const k of TRACE_KEYS) c[k] = d[k].slice();
  return c;
}

function setPaused(p) {
  paused = p;
  // What is on screen stays as it was while the live trace goes on filling.
  if (p) for (const tile of tiles.values()) if (tile.shown === tile.trace) tile.shown = copyTrace(tile.trace);
  document.getElementById("pause").textContent = p ? "resume" : "pause";
  if (!p) {
    zoomed = false;
    document.getElementById("live").hidden = true;
    for (const tile of tiles.values()) tile.dirty = true;
  }
}

function sendView() {
  if (socket && socket.readyState === WebSocket.OPEN) {
    socket.send(JSON.stringify({ type: "view", span_s: spanS, width_px: plotWidth() }));
  }
}

function setLink(cls, text) {
  const el = document.getElementById("link");
  el.className = "badge " + cls;
  el.textContent = text;
}

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  socket = ws;
  ws.onopen = () => {
    setLink("alive", "connected");
    lastMessage = Date.now();
    // The console sends every record it keeps to a new connection: start the tables afresh.
    for (const tile of tiles.values()) resetAttempts(tile);
    sendView();
  };
  ws.onmessage = (ev) => {
    lastMessage = Date.now();
    const m = JSON.parse(ev.data);
    if (m.type === "tick") { setLink("alive", "connected"); onTick(m); }
    else if (m.type === "range") onRange(m);
    else if (m.type === "ack") { const t = tiles.get(m.ack.cavity); if (t) showAck(t, m.ack); }
  };
  ws.onclose = (ev) => {
    setLink("gone", "console connection lost" + (ev.reason ? ": " + ev.reason : "") + "; retrying");
    setTimeout(connect, 1000);
  };
}

async function start() {
  try {
    const st = await (await fetch("/api/state")).json();
    STATES = st.states;
    allowCommands = st.allow_commands && token !== "";
    if (st.allow_commands && token === "") {
      document.getElementById("mode").textContent = "commands need the URL with ?token= that the console printed";
    }
  } catch (e) { /* the socket will say */ }
  document.getElementById("span").addEventListener("change", (e) => {
    spanS = Number(e.target.value);
    for (const tile of tiles.values()) tile.trace = emptyTrace();
    setPaused(false);
    sendView();
  });
  document.getElementById("pause").addEventListener("click", () => setPaused(!paused));
  document.getElementById("live").addEventListener("click", () => setPaused(false));
  window.addEventListener("resize", () => {
    for (const tile of tiles.values()) for (const ch of tile.charts) ch.setSize({ width: plotWidth(), height: 150 });
    sendView();
  });
  connect();
  requestAnimationFrame(render);
}

start();
