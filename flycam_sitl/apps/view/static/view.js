// flycam-sitl live view: one Server-Sent-Events stream (/events) of frames; no external resources.
"use strict";
const $ = (id) => document.getElementById(id);
const MODE_COLOURS = {
  HOLD: "#1f77b4", TAKEOFF: "#ff7f0e", LAND: "#9467bd", RTL: "#d62728",
  READY: "#7f7f7f", OFFBOARD: "#2ca02c", POSCTL: "#8c564b",
};
const TABLE_PERIOD_MS = 250; // the table is redrawn at most 4 times a second (1000 rows)
const HISTORY_S = 60;

const view = {
  frame: null, session: -1, state: "", sortKey: "id", sortDir: 1, history: [],
  box: null, lastTable: 0, counts: [], source: null, drawn: 0, // drawn: frames drawn since the page loaded
};

function logEvent(text) {
  const li = document.createElement("li");
  li.textContent = new Date().toISOString().substring(11, 19) + " " + text;
  $("events").prepend(li);
  while ($("events").children.length > 50) $("events").lastChild.remove();
}

function connect() {
  const es = new EventSource("events");
  view.source = es;
  es.onopen = () => { $("conn").textContent = "connected"; logEvent("stream connected"); };
  es.onerror = () => {
    $("conn").textContent = "reconnecting";
    if (es.readyState === EventSource.CLOSED) setTimeout(connect, 1000); // the browser gave up: start again
  };
  es.onmessage = (ev) => onFrame(JSON.parse(ev.data));
}

function modeName(f, i) {
  return f.mode.length > i ? (f.modes[f.mode[i]] || "?") : "?";
}

function onFrame(f) {
  if (f.state !== view.state) {
    logEvent("fleet " + f.state);
    view.state = f.state;
  }
  if (f.state === "live" && f.session !== view.session) {
    logEvent("fleet session " + f.session + ": " + f.n + " vehicles");
    view.session = f.session;
    view.history = [];
    view.box = null;
  }
  view.frame = f;
  const now = performance.now();
  view.counts.push(now);
  while (view.counts.length && now - view.counts[0] > 2000) view.counts.shift();
  $("fleet-state").textContent = f.state;
  $("session").textContent = f.session;
  $("nveh").textContent = f.n;
  $("simt").textContent = f.t.toFixed(2);
  $("rate").textContent = (view.counts.length / 2).toFixed(1);
  $("agents").textContent = f.agents;
  $("target").textContent = f.target ? (f.target.t_mission === null ? "waiting" : "t+" + f.target.t_mission.toFixed(1) + " s") : "-";
  if (f.error && f.error.length) {
    const mean = f.error.reduce((a, b) => a + b, 0) / f.error.length;
    view.history.push([f.t, mean, Math.max(...f.error)]);
    while (view.history.length && f.t - view.history[0][0] > HISTORY_S) view.history.shift();
  }
  drawMap(f);
  drawError();
  view.drawn += 1;
  if (now - view.lastTable >= TABLE_PERIOD_MS) {
    view.lastTable = now;
    drawTable(f);
  }
}

function bounds(f) {
  let lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
  const add = (e, n) => { lo = [Math.min(lo[0], e), Math.min(lo[1], n)]; hi = [Math.max(hi[0], e), Math.max(hi[1], n)]; };
  for (let i = 0; i < f.n; i++) add(f.east[i], f.north[i]);
  if (f.target) add(f.target.east, f.target.north);
  (f.slots || []).forEach((s) => add(s[1], s[0]));
  const pad = 3;
  const b = [lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad];
  if (!view.box) { view.box = b; return b; }
  // grow at once, shrink slowly: the picture does not jump
  const o = view.box;
  view.box = [Math.min(b[0], o[0] * 0.95 + b[0] * 0.05), Math.min(b[1], o[1] * 0.95 + b[1] * 0.05),
    Math.max(b[2], o[2] * 0.95 + b[2] * 0.05), Math.max(b[3], o[3] * 0.95 + b[3] * 0.05)];
  return view.box;
}

function linkColour(age) {
  if (age < 0) return "#999";
  return age < 1.5 ? "#2ca02c" : age < 5 ? "#ff9900" : "#d62728";
}

function drawMap(f) {
  const c = $("map"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!f.n) { g.fillText("no fleet (" + f.state + ")", 20, 30); return; }
  const b = bounds(f);
  const s = Math.min(c.width / (b[2] - b[0]), c.height / (b[3] - b[1]));
  const X = (e) => (e - b[0]) * s + (c.width - (b[2] - b[0]) * s) / 2;
  const Y = (n) => c.height - ((n - b[1]) * s + (c.height - (b[3] - b[1]) * s) / 2);
  drawGrid(g, c, b, s, X, Y);
  if (f.target) drawTarget(g, f.target, s, X, Y);
  const r = f.n > 200 ? 4 : 7;
  for (let i = 0; i < f.n; i++) {
    const x = X(f.east[i]), y = Y(f.north[i]), a = (f.yaw[i] * Math.PI) / 180;
    const col = MODE_COLOURS[modeName(f, i)] || "#444";
    const dx = Math.sin(a), dy = -Math.cos(a);
    g.beginPath();
    g.moveTo(x + dx * r * 1.6, y + dy * r * 1.6);
    g.lineTo(x - dx * r + dy * r * 0.8, y - dy * r - dx * r * 0.8);
    g.lineTo(x - dx * r - dy * r * 0.8, y - dy * r + dx * r * 0.8);
    g.closePath();
    g.fillStyle = f.armed[i] ? col : "#fff";
    g.fill();
    g.lineWidth = 1.5;
    g.strokeStyle = col;
    g.stroke();
    if (f.n <= 200) { // link health: a ring around the vehicle
      g.beginPath();
      g.arc(x, y, r * 2, 0, 2 * Math.PI);
      g.strokeStyle = linkColour(f.link_age[i] ?? -1);
      g.stroke();
    }
    g.lineWidth = 1;
    if (f.n <= 60) {
      g.fillStyle = "#000";
      g.fillText(String(i + 1), x + 2 * r + 2, y - r);
      const batt = f.battery[i] ?? 0; // battery: a bar beside the ring
      g.fillStyle = batt > 30 ? "#2ca02c" : "#d62728";
      g.fillRect(x + 2 * r + 2, y + 2, (batt / 100) * 14, 3);
    }
  }
  g.strokeStyle = "#000"; // the formation slots, on top: a vehicle in its slot shows an x on it
  (f.slots || []).forEach((p) => { const x = X(p[1]), y = Y(p[0]); g.beginPath(); g.moveTo(x - 5, y - 5); g.lineTo(x + 5, y + 5); g.moveTo(x + 5, y - 5); g.lineTo(x - 5, y + 5); g.stroke(); });
}

function drawGrid(g, c, b, s, X, Y) {
  const step = [1, 2, 5, 10, 20, 50, 100, 200, 500].find((v) => v * s >= 50) || 1000;
  g.strokeStyle = "#eee"; g.fillStyle = "#999";
  for (let e = Math.ceil(b[0] / step) * step; e <= b[2]; e += step) { g.beginPath(); g.moveTo(X(e), 0); g.lineTo(X(e), c.height); g.stroke(); g.fillText(e + " E", X(e) + 2, c.height - 3); }
  for (let n = Math.ceil(b[1] / step) * step; n <= b[3]; n += step) { g.beginPath(); g.moveTo(0, Y(n)); g.lineTo(c.width, Y(n)); g.stroke(); g.fillText(n + " N", 2, Y(n) - 2); }
}

function drawTarget(g, t, s, X, Y) {
  const a = (t.yaw_deg * Math.PI) / 180, ca = Math.cos(a), sa = Math.sin(a);
  const pts = [[0.5, -0.5], [0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5]].map(([l, w]) => {
    const n = t.north + ca * l * t.length - sa * w * t.width, e = t.east + sa * l * t.length + ca * w * t.width;
    return [X(e), Y(n)];
  });
  g.beginPath(); pts.forEach((p, k) => (k ? g.lineTo(p[0], p[1]) : g.moveTo(p[0], p[1]))); g.closePath();
  g.fillStyle = "rgba(0,0,0,0.15)"; g.fill(); g.strokeStyle = "#000"; g.lineWidth = 2; g.stroke(); g.lineWidth = 1;
}

function drawError() {
  const c = $("err"), g = c.getContext("2d"), h = view.history;
  g.clearRect(0, 0, c.width, c.height);
  if (h.length < 2) { g.fillStyle = "#999"; g.fillText("no formation (needs agents, --zenoh and --mission)", 10, 20); return; }
  const t0 = h[0][0], t1 = h[h.length - 1][0], top = Math.max(...h.map((p) => p[2])) * 1.1 || 1;
  const X = (t) => 40 + ((t - t0) / Math.max(t1 - t0, 1e-6)) * (c.width - 50), Y = (v) => c.height - 15 - (v / top) * (c.height - 25);
  g.strokeStyle = "#ccc"; g.beginPath(); g.moveTo(40, Y(0)); g.lineTo(c.width - 10, Y(0)); g.stroke();
  [[1, "#1f77b4", "mean"], [2, "#d62728", "max"]].forEach(([k, col, name], j) => {
    g.strokeStyle = col; g.beginPath(); h.forEach((p, i) => (i ? g.lineTo(X(p[0]), Y(p[k])) : g.moveTo(X(p[0]), Y(p[k])))); g.stroke();
    g.fillStyle = col; g.fillText(name + " " + h[h.length - 1][k].toFixed(3) + " m", 50 + j * 120, 12);
  });
  g.fillStyle = "#666"; g.fillText(top.toFixed(2) + " m", 2, 12); g.fillText("sim t " + t0.toFixed(0) + " .. " + t1.toFixed(0) + " s", c.width - 150, c.height - 3);
}

function rows(f) {
  const out = [];
  for (let i = 0; i < f.n; i++) {
    out.push({ id: i + 1, mode: modeName(f, i), armed: f.armed[i] ?? 0, battery: f.battery[i] ?? 0,
      link: f.link_age[i] ?? -1, north: f.north[i], east: f.east[i], alt: f.alt[i],
      error: f.error && i < f.error.length ? f.error[i] : null, failsafe: f.failsafe[i] ?? 0 });
  }
  const k = view.sortKey, d = view.sortDir;
  out.sort((a, b) => {
    const va = a[k] ?? -Infinity, vb = b[k] ?? -Infinity;
    return (va < vb ? -1 : va > vb ? 1 : a.id - b.id) * d;
  });
  return out;
}

function drawTable(f) {
  const html = rows(f).map((r) => '<tr data-id="' + r.id + '" data-mode="' + r.mode + '"' + (r.failsafe ? ' class="bad"' : "") + ">" +
    "<td>" + r.id + '</td><td class="mode" style="color:' + (MODE_COLOURS[r.mode] || "#444") + '">' + r.mode + "</td>" +
    "<td>" + (r.armed ? "yes" : "no") + "</td><td>" + r.battery + "</td><td>" + (r.link < 0 ? "-" : r.link.toFixed(1)) + "</td>" +
    '<td class="north">' + r.north.toFixed(2) + '</td><td class="east">' + r.east.toFixed(2) + '</td><td class="alt">' + r.alt.toFixed(2) + "</td>" +
    "<td>" + (r.error === null ? "-" : r.error.toFixed(3)) + "</td></tr>").join("");
  document.querySelector("#vehicles tbody").innerHTML = html;
}

function setupTable() {
  document.querySelectorAll("#vehicles th").forEach((th) => {
    th.addEventListener("click", () => {
      const k = th.dataset.key;
      view.sortDir = view.sortKey === k ? -view.sortDir : 1;
      view.sortKey = k;
      document.querySelectorAll("#vehicles th").forEach((o) => o.classList.remove("sorted", "up"));
      th.classList.add("sorted");
      if (view.sortDir < 0) th.classList.add("up");
      if (view.frame) drawTable(view.frame);
    });
  });
  $("legend").innerHTML = Object.entries(MODE_COLOURS).map(([m, c]) => '<span><i style="background:' + c + '"></i>' + m + "</span>").join("") +
    "<span>hollow: disarmed; ring: link (green &lt; 1.5 s, orange &lt; 5 s, red stale, grey none)</span>";
}

setupTable();
connect();
