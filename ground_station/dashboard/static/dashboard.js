// Flotilla live dashboard: one WebSocket of snapshots (ground_station/dashboard/snapshot.py),
// drawn on two canvases and a few tables; commands are POSTed to /api/ctl with the run's token.
"use strict";

const STATE_COLOURS = {
  at_task: "#2e9d47", transit: "#2f6fd6", stale: "#e08a00", silent: "#c9a400",
  estopped: "#d0021b", lost: "#888888", held: "#8a3fc2",
};
const TASK_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                      "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
const TABLE_PERIOD_MS = 200;   // tables redrawn at most 5 times a second; canvases every update

// what the tests and the bench read
const flotilla = window.flotilla = {
  updates: 0, drawn: 0, busyMs: 0, seqGaps: 0, lastSeq: null, rate: null, state: null, mission: null,
  drawnBoats: [], ctl: [],
};
const $ = (id) => document.getElementById(id);
let mission = null;
let countHistory = [];     // [t_s, [X]] at each change
let lastTables = 0;
let rateWindow = [];

function taskColour(i) { return TASK_COLOURS[i % TASK_COLOURS.length]; }
function fmtAge(s) { return s == null ? "-" : (s < 10 ? (1000 * s).toFixed(0) + " ms" : s.toFixed(0) + " s"); }
function esc(s) { return String(s).replace(/[&<>"]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c])); }

// ---- the token: from the URL's #token=..., kept for this tab only ----------------
(function () {
  const m = /token=([^&]+)/.exec(location.hash);
  if (m) { sessionStorage.setItem("flotilla-token", decodeURIComponent(m[1])); history_replace(); }
  $("token").value = sessionStorage.getItem("flotilla-token") || "";
  $("token").addEventListener("change", () => sessionStorage.setItem("flotilla-token", $("token").value));
  function history_replace() { window.history.replaceState(null, "", location.pathname); }
})();

// ---- commands ---------------------------------------------------------------------
async function ctl(action, target) {
  const t0 = performance.now();
  $("ctl-status").textContent = `${action} ${target}: sent`;
  let out;
  try {
    const r = await fetch("/api/ctl", {
      method: "POST",
      headers: {"Content-Type": "application/json", "X-Flotilla-Token": $("token").value},
      body: JSON.stringify({action, target}),
    });
    out = await r.json();
    out.http = r.status;
  } catch (e) {
    out = {status: "error", detail: String(e), http: 0};
  }
  out.action = action; out.target = target; out.ms = Math.round(performance.now() - t0);
  flotilla.ctl.push(out);
  const line = `${action} ${target}: ${out.status} (${out.ms} ms) ${out.detail || ""}`;
  $("ctl-status").textContent = line;
  const div = document.createElement("div");
  div.textContent = new Date().toLocaleTimeString() + "  " + line;
  if (out.status === "refused" || out.status === "incomplete" || out.http >= 400) div.className = "bad";
  $("ctl-log").prepend(div);
  return out;
}
$("estop").addEventListener("click", () => ctl("estop", "all"));
$("pause").addEventListener("click", () => ctl("pause", "all"));
$("resume").addEventListener("click", () => ctl("resume", "all"));
$("hold").addEventListener("click", () => ctl("hold", $("target").value));
$("release").addEventListener("click", () => ctl("release", $("target").value));

// ---- the tank ------------------------------------------------------------------------
function tankTransform(canvas) {
  const [w, h] = mission.site_size_m;
  const pad = 20;
  const s = Math.min((canvas.width - 2 * pad) / w, (canvas.height - 2 * pad) / h);
  return {s, x: (xm) => pad + xm * s, y: (ym) => canvas.height - pad - ym * s};
}

function fitTank() {
  const c = $("tank");
  const [w, h] = mission.site_size_m;
  c.height = Math.round(c.width * (h / w)) + 40;
}

function drawTank(st) {
  const c = $("tank"), g = c.getContext("2d"), T = tankTransform(c);
  const [w, h] = mission.site_size_m;
  g.clearRect(0, 0, c.width, c.height);
  g.fillStyle = "#dcecf7"; g.strokeStyle = "#567";
  g.fillRect(T.x(0), T.y(h), w * T.s, h * T.s); g.strokeRect(T.x(0), T.y(h), w * T.s, h * T.s);
  mission.tasks.forEach((t, i) => {
    const x = T.x(t.x_m), y = T.y(t.y_m);
    g.fillStyle = taskColour(i) + "22";
    g.beginPath(); g.arc(x, y, mission.capture_radius_m * T.s, 0, 2 * Math.PI); g.fill();
    g.setLineDash([5, 4]); g.strokeStyle = taskColour(i);
    g.beginPath(); g.arc(x, y, mission.circle_radius_m * T.s, 0, 2 * Math.PI); g.stroke();
    g.setLineDash([]);
    g.fillStyle = taskColour(i); g.beginPath(); g.arc(x, y, 3, 0, 2 * Math.PI); g.fill();
    g.font = "bold 13px system-ui"; g.fillText(`${t.name}  ${st.counts[i]}/${t.target}`, x + 6, y - 6);
  });
  const b = st.boats, n = mission.boats.length, size = Math.max(5, Math.min(12, 0.12 * T.s));
  const drawn = [];
  for (let i = 0; i < n; i++) {
    if (b.x_m[i] == null) continue;
    const x = T.x(b.x_m[i]), y = T.y(b.y_m[i]), yaw = b.yaw_rad[i];
    g.save(); g.translate(x, y); g.rotate(-yaw);        // canvas y points down: yaw turns the other way
    g.fillStyle = STATE_COLOURS[b.state[i]] || "#000"; g.strokeStyle = "#000";
    g.beginPath(); g.moveTo(size * 1.4, 0); g.lineTo(-size, size * 0.8); g.lineTo(-size * 0.5, 0);
    g.lineTo(-size, -size * 0.8); g.closePath(); g.fill(); g.stroke();
    g.restore();
    if (n <= 16) { g.fillStyle = "#123"; g.font = "11px system-ui"; g.fillText(mission.boats[i], x + 8, y + 12); }
    drawn.push([mission.boats[i], Math.round(x), Math.round(y)]);
  }
  flotilla.drawnBoats = drawn;
}

// ---- counts over time ------------------------------------------------------------------
function drawPlot(st) {
  const c = $("plot"), g = c.getContext("2d");
  const L = 36, R = 8, Tp = 8, B = 24, W = c.width - L - R, H = c.height - Tp - B;
  let N = 1;                           // the y axis: up to the largest count, target or band edge
  for (const t of mission.tasks) N = Math.max(N, t.target, t.band ? t.band[1] : 0);
  for (const [, x] of countHistory) for (const v of x) N = Math.max(N, v);
  N = Math.ceil(N + 0.5);
  const tEnd = Math.max(10, st.t_s);
  const b0 = mission.tasks[0].band;
  const sameBand = !!b0 && mission.tasks.every((t) => t.band && t.band[0] === b0[0] && t.band[1] === b0[1]);
  const X = (t) => L + (t / tEnd) * W, Y = (v) => Tp + H - (v / N) * H;
  g.clearRect(0, 0, c.width, c.height);
  g.strokeStyle = "#999"; g.strokeRect(L, Tp, W, H);
  g.fillStyle = "#445"; g.font = "11px system-ui";
  g.fillText("0", L - 12, Y(0) + 4); g.fillText(String(N), L - 8 - 7 * String(N).length, Y(N) + 4);
  g.fillText(String(Math.round(N / 2)), L - 8 - 7 * String(Math.round(N / 2)).length, Y(Math.round(N / 2)) + 4);
  g.save(); g.translate(10, Tp + H / 2 + 20); g.rotate(-Math.PI / 2); g.fillText("robots", 0, 0); g.restore();
  g.fillText("0 s", L, c.height - 6); g.fillText(`${tEnd.toFixed(0)} s`, L + W - 30, c.height - 6);
  g.fillText("station time (s)", L + W / 2 - 40, c.height - 6);
  mission.tasks.forEach((t, i) => {
    const col = taskColour(i);
    if (t.band && !(sameBand && i > 0)) {         // one grey band when every task has the same
      g.fillStyle = sameBand ? "#00000018" : col + "26";
      g.fillRect(L, Y(t.band[1]), W, Y(t.band[0]) - Y(t.band[1]));
    }
    g.setLineDash([6, 4]); g.strokeStyle = col; g.beginPath();
    g.moveTo(L, Y(t.target)); g.lineTo(L + W, Y(t.target)); g.stroke(); g.setLineDash([]);
    g.lineWidth = 2; g.beginPath();
    let prev = null;
    for (const [tt, x] of countHistory) {
      if (prev === null) g.moveTo(X(tt), Y(x[i])); else { g.lineTo(X(tt), Y(prev)); g.lineTo(X(tt), Y(x[i])); }
      prev = x[i];
    }
    if (prev !== null) g.lineTo(X(st.t_s), Y(prev));
    g.stroke(); g.lineWidth = 1;
  });
}

// ---- tables --------------------------------------------------------------------------------
function drawTables(st) {
  const rows = mission.tasks.map((t, i) => {
    const band = t.band ? `${t.band[0].toFixed(1)}-${t.band[1].toFixed(1)}` : "-";
    const tm = st.time_mean[i] == null ? "-" : st.time_mean[i].toFixed(2);
    return `<tr data-task="${esc(t.name)}"><td><i style="color:${taskColour(i)}">&#9632;</i> ${esc(t.name)}</td>` +
      `<td class="x${st.outside[i] ? " outside" : ""}">${st.counts[i]}</td><td>${t.target}</td>` +
      `<td>${band}</td><td>${tm}</td></tr>`;
  });
  $("counts").tBodies[0].innerHTML = rows.join("");
  $("links").tBodies[0].innerHTML = st.links.map(([name, value, warn]) =>
    `<tr><td>${esc(name)}</td><td style="text-align:left">${esc(value)}</td>` +
    `<td class="${warn ? "bad" : ""}" style="text-align:left">${warn ? "! " + esc(warn) : "ok"}</td></tr>`).join("");
  const b = st.boats, tn = (k) => (k == null ? "-" : mission.tasks[k].name);
  $("boats").tBodies[0].innerHTML = mission.boats.map((name, i) => {
    const tel = b.telemetry[i] == null ? "-" : (mission.boat_states[b.telemetry[i]] || b.telemetry[i]);
    const bad = !(b.state[i] === "at_task" || b.state[i] === "transit") || b.unresponsive[i];
    return `<tr data-boat="${esc(name)}" data-state="${b.state[i]}" data-telemetry="${esc(tel)}">` +
      `<td>${esc(name)}</td><td class="${bad ? "bad" : ""}" style="color:${STATE_COLOURS[b.state[i]]}">` +
      `${b.state[i]}${b.stopped[i] ? " (" + b.stopped[i] + ")" : ""}${b.unresponsive[i] ? " (no ACKs)" : ""}</td>` +
      `<td>${esc(tel)}</td><td>${tn(b.task[i])}</td><td>${tn(b.commanded[i])}</td>` +
      `<td>${fmtAge(b.pose_age_s[i])}</td><td>${fmtAge(b.heard_age_s[i])}</td>` +
      `<td>${b.switches[i]}</td><td>${b.pending[i]}</td></tr>`;
  }).join("");
  $("switch-log").innerHTML = st.switch_log.slice().reverse().map(([t, boat, src, dst]) =>
    `<div>${t.toFixed(2)} s  ${esc(boat)}  ${tn(src)} &rarr; ${tn(dst)}</div>`).join("") || "no switch yet";
}

function drawHeader(st) {
  $("t").textContent = st.t_s.toFixed(1);
  $("phase").textContent = st.phase;
  $("elapsed").textContent = `${st.elapsed_s.toFixed(1)} of ${st.duration_s} s`;
  $("switches").textContent = st.switches;
  $("team").textContent = `${st.team} of ${mission.n_robots}`;
  $("paused").hidden = !st.paused;
  const warn = st.links.some((r) => r[2]);
  $("conn").className = "pill" + (warn ? " warn" : "");
}

// ---- the stream ------------------------------------------------------------------------------
let reloading = false;
async function reloadMission() {      // the band arrives once the mission started and the model is solved
  reloading = true;
  try { const r = await fetch("/api/mission"); if (r.ok) mission = flotilla.mission = await r.json(); }
  finally { reloading = false; }
}

function onState(st) {
  const now = performance.now();
  if (st.info_version !== mission.info_version && !reloading) reloadMission();
  flotilla.updates++;
  if (flotilla.lastSeq !== null && st.seq !== flotilla.lastSeq + 1) flotilla.seqGaps++;
  flotilla.lastSeq = st.seq;
  flotilla.state = st;
  rateWindow.push(now);
  while (rateWindow.length && rateWindow[0] < now - 2000) rateWindow.shift();
  if (rateWindow.length > 1) {
    flotilla.rate = 1000 * (rateWindow.length - 1) / (rateWindow[rateWindow.length - 1] - rateWindow[0]);
    $("rate").textContent = flotilla.rate.toFixed(1);
  }
  const last = countHistory.length ? countHistory[countHistory.length - 1] : null;
  if (!last || last[1].join() !== st.counts.join()) countHistory.push([st.t_s, st.counts]);
  drawHeader(st);
  drawTank(st);
  drawPlot(st);
  if (now - lastTables >= TABLE_PERIOD_MS) { lastTables = now; drawTables(st); }
  flotilla.drawn++;
  flotilla.busyMs += performance.now() - now;      // this page's own time per update
}

async function loadMission() {
  for (;;) {
    const r = await fetch("/api/mission");
    if (r.ok) return r.json();
    $("conn").textContent = "waiting for the daemon";
    await new Promise((ok) => setTimeout(ok, 500));
  }
}

async function start() {
  mission = flotilla.mission = await loadMission();
  $("name").textContent = mission.name;
  document.title = `Flotilla: ${mission.name}`;
  if (mission.replay) {               // flotilla replay --dashboard: a recording takes no commands
    document.title += " (replay)";
    $("replay").hidden = false;
    $("replay").textContent = `REPLAY of ${mission.replay.file} at ${mission.replay.speed}x`;
    for (const el of [$("estop"), document.querySelector(".controls"), $("ctl-log"), $("ctl-head")]) {
      el.style.display = "none";       // (the stylesheet's display would beat the hidden attribute)
    }
  }
  for (const name of mission.boats) {
    const o = document.createElement("option"); o.value = o.textContent = name; $("target").append(o);
  }
  $("legend").innerHTML = Object.entries(STATE_COLOURS).map(([s, c]) =>
    `<span><i style="background:${c}"></i>${s}</span>`).join("");
  fitTank();
  countHistory = (await (await fetch("/api/history")).json()).history;
  connect();
}

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => { $("conn").textContent = mission.replay ? "replay" : "live"; };
  ws.onmessage = (ev) => onState(JSON.parse(ev.data));
  ws.onclose = () => { $("conn").textContent = "disconnected"; setTimeout(connect, 1000); };
}

start();
