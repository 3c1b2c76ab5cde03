// gcs serve: the live map. Plain JS + SVG, no external resources. Map y is -north so north is up.
"use strict";
const SVGNS = "http://www.w3.org/2000/svg";
const COLOURS = ["#1e88e5", "#8e24aa", "#00897b", "#f4511e", "#6d4c41", "#3949ab", "#c0ca33", "#d81b60"];
const TIMELINE_POINTS = 600;
const token = new URLSearchParams(location.search).get("token");
const $ = (id) => document.getElementById(id);
const S = {geometry: null, frame: null, frames: 0, actions: false, timeline: [], draw: null,
           targets: new Map(), vehicles: new Map(), rows: new Map(), pending: null};
window.gcs = S;  // for the operator's console and the browser test

function el(tag, attrs, parent) {
  const e = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}
function pts(poly) { return poly.map(([x, y]) => `${x},${-y}`).join(" "); }
function fmt(v, d = 1) { return v === null || v === undefined ? "-" : Number(v).toFixed(d); }
function colour(id) { return COLOURS[(id - 1) % COLOURS.length]; }
function latlon(e, n) {
  if (!S.geometry) return "(no mission yet)";
  const o = S.geometry.origin;
  const lat = o.lat + n * o.deg_per_m, lon = o.lon + e * o.deg_per_m / Math.cos(o.lat * Math.PI / 180);
  return `${lat.toFixed(6)}, ${lon.toFixed(6)}`;
}
function message(text, kind) { const m = $("message"); m.textContent = text; m.className = kind; }
function authHeaders() { return token ? {"Authorization": "Bearer " + token} : {}; }

// ---------------------------------------------------------------- the mission's static layers
function drawGeometry(g) {
  S.geometry = g;
  const layer = $("layer-static");
  layer.replaceChildren();
  $("layer-targets").replaceChildren();
  S.targets.clear();
  S.zonesDrawn = null;
  if (!g) return;
  $("mission").textContent = `mission ${g.name} rev ${g.revision}`;
  const xs = g.roi.map((p) => p[0]), ys = g.roi.map((p) => p[1]);
  const pad = 0.05 * Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys));
  $("map").setAttribute("viewBox", `${Math.min(...xs) - pad} ${-Math.max(...ys) - pad} ` +
    `${Math.max(...xs) - Math.min(...xs) + 2 * pad} ${Math.max(...ys) - Math.min(...ys) + 2 * pad}`);
  el("polygon", {class: "roi", points: pts(g.roi)}, layer);
  for (const h of g.holes) el("polygon", {class: "hole", points: pts(h)}, layer);
  for (const h of g.homes) {
    const r = el("rect", {class: "home", x: h.position[0] - 4, y: -h.position[1] - 4, width: 8, height: 8}, layer);
    el("title", {}, r).textContent = `home of vehicle ${h.vehicle}`;
  }
  for (const t of g.targets) {
    const c = el("circle", {class: "target", cx: t.position[0], cy: -t.position[1], r: 7, "data-id": t.id}, $("layer-targets"));
    const label = el("text", {class: "target-label", x: t.position[0] + 9, y: -t.position[1] - 6}, $("layer-targets"));
    label.textContent = t.id;
    S.targets.set(t.id, {circle: c, title: el("title", {}, c), pos: t.position});
  }
}

function drawZones(zones) {
  const layer = $("layer-zones"), margin = S.geometry ? S.geometry.nfz_margin_m : 0;
  const sig = JSON.stringify([margin, zones]);
  if (sig === S.zonesDrawn) return;  // redrawn on change only: the remove buttons must stay clickable
  S.zonesDrawn = sig;
  layer.replaceChildren();
  for (const z of zones) {
    if (z.kind === "nfz" && margin > 0)  // the clearance every path keeps: a stroke 2 x margin wide, half of it outside
      el("polygon", {class: "nfz-margin", points: pts(z.polygon), "stroke-width": 2 * margin}, layer);
    const p = el("polygon", {class: z.kind, points: pts(z.polygon), "data-id": z.id}, layer);
    el("title", {}, p).textContent = z.kind === "nfz" ? `no-fly zone ${z.id} (margin ${margin} m)${z.template ? "" : ", added in flight"}`
      : `threat ${z.id}, ${z.penalty}/m${z.template ? "" : ", added in flight"}`;
    const [x, y] = z.polygon[0];
    el("text", {class: "zone-label", x: x, y: -y - 3}, layer).textContent = z.id;
  }
  const list = $("zones");
  list.replaceChildren();
  const flight = zones.filter((z) => !z.template);
  if (!flight.length) { const li = document.createElement("li"); li.className = "none"; li.textContent = "none"; list.appendChild(li); }
  for (const z of flight) {
    const li = document.createElement("li");
    li.dataset.id = z.id;
    li.textContent = `${z.kind === "nfz" ? "no-fly zone" : "threat"} ${z.id} `;
    const b = document.createElement("button");
    b.type = "button"; b.textContent = "remove"; b.className = "remove-zone";
    b.onclick = () => act({action: z.kind + "_remove", id: z.id, vehicle: "all"});
    li.appendChild(b);
    list.appendChild(li);
  }
}

// ---------------------------------------------------------------- live frames
function drawTargets(targets) {
  const ecis = targets.map((t) => t.eci || 0), top = Math.max(1e-9, ...ecis);
  for (const t of targets) {
    const m = S.targets.get(t.id);
    if (!m) continue;
    const f = Math.min(1, (t.eci || 0) / top);
    m.circle.setAttribute("fill", `hsl(${Math.round(120 * (1 - f))}, 70%, 48%)`);
    m.circle.dataset.idleness = t.idleness === null ? "" : t.idleness;
    m.circle.dataset.eci = t.eci === null ? "" : t.eci;
    m.title.textContent = `${t.id}: idleness ${t.known ? "" : "≤ "}${fmt(t.idleness)} s, ECI ${fmt(t.eci, 4)}` +
      (t.known ? "" : " (not observed since gcs serve started)") + `\n${latlon(m.pos[0], m.pos[1])}`;
  }
}

function drawVehicles(vehicles) {
  const layer = $("layer-vehicles"), paths = $("layer-paths");
  paths.replaceChildren();
  for (const v of vehicles) {
    let g = S.vehicles.get(v.id);
    if (!g) {
      const root = el("g", {"data-vehicle": v.id}, layer);
      g = {root, body: el("polygon", {class: "vehicle", points: "0,-12 7,8 0,4 -7,8", fill: colour(v.id)}, root),
           label: el("text", {class: "vehicle-label", x: 10, y: -8}, root)};  // the body turns, the label stays upright
      g.title = el("title", {}, g.body);
      S.vehicles.set(v.id, g);
    }
    g.root.style.display = v.position ? "" : "none";
    g.body.setAttribute("class", v.lost ? "vehicle lost" : "vehicle");
    g.label.textContent = v.lost ? `${v.id} LOST` : `${v.id}`;
    if (!v.position) continue;
    const [x, y] = v.position;
    g.root.setAttribute("transform", `translate(${x},${-y})`);
    g.body.setAttribute("transform", `rotate(${v.heading || 0})`);
    g.root.dataset.x = x; g.root.dataset.y = y;
    g.title.textContent = `vehicle ${v.id}: ${v.mode || "-"}, ${v.intention || "-"}, committed ${v.committed || "-"}` +
      `\nE ${fmt(x, 0)} N ${fmt(y, 0)} m @ ${fmt(v.alt, 0)} m, heading ${fmt(v.heading, 0)}°\n${latlon(x, y)}`;
    if (v.lost) continue;
    const c = colour(v.id);
    if (v.trail.length > 1) el("polyline", {class: "trail", points: pts(v.trail), stroke: c}, paths);
    if (v.path.length) el("polyline", {class: "path", points: pts([v.position, ...v.path]), stroke: c}, paths);
    const t = v.committed && S.targets.get(v.committed);
    if (t) el("line", {class: "commit", x1: x, y1: -y, x2: t.pos[0], y2: -t.pos[1], stroke: c}, paths);
  }
}

const COLUMNS = ["id", "state", "mode", "intention", "committed", "fuel", "link", "rev", "zones", "counters"];

function panelRow(v) {
  // rows are kept and updated in place: rebuilding them at every frame would pull buttons from under a click
  let row = S.rows.get(v.id);
  if (row) return row;
  const tr = document.createElement("tr");
  tr.dataset.vehicle = v.id;
  row = {tr, cells: {}};
  for (const c of COLUMNS) { const td = document.createElement("td"); td.className = c; tr.appendChild(td); row.cells[c] = td; }
  const td = document.createElement("td");
  for (const a of ["rtl", "hold", "resume"]) {
    const b = document.createElement("button");
    b.type = "button"; b.textContent = a; b.dataset.act = a; b.dataset.vehicle = v.id;
    td.appendChild(b);
  }
  tr.appendChild(td);
  const after = [...S.rows.keys()].filter((id) => id > v.id).sort((a, b) => a - b)[0];
  $("vehicles").insertBefore(tr, after === undefined ? null : S.rows.get(after).tr);
  S.rows.set(v.id, row);
  const o = document.createElement("option"); o.value = String(v.id); $("vehicle-ids").appendChild(o);
  return row;
}

function drawPanel(vehicles) {
  for (const v of vehicles) {
    const row = panelRow(v), tr = row.tr, c = v.counters || {};
    tr.dataset.lost = v.lost;
    if (v.position) { tr.dataset.x = v.position[0]; tr.dataset.y = v.position[1]; }
    tr.className = v.lost ? "lost" : "";
    const text = {
      id: v.id, state: v.lost ? (v.alive ? "LOST (no state)" : "LOST") : (v.flags.join(" ") || "ok"),
      mode: v.mode || "-", intention: v.intention || "-", committed: v.committed || "-", fuel: fmt(v.fuel),
      link: v.link_age === null ? "-" : `${fmt(v.link_age)} s`, rev: v.revision === null ? "-" : v.revision,
      zones: v.zones === null ? "-" : (v.zones.join(",") || "none"),
      counters: ["deadline_misses", "rounds_timed_out", "rejected_gcs", "dropped_messages"].map((k) => c[k] ?? "-").join(" / "),
    };
    row.cells.counters.title = Object.entries(c).map(([k, n]) => `${k} ${n}`).join("\n");
    for (const k of COLUMNS) if (row.cells[k].textContent !== String(text[k])) row.cells[k].textContent = text[k];
  }
}

function drawTimeline(frame) {
  if (frame.fleet.eci === null) return;
  S.timeline.push([frame.t, frame.fleet.eci, frame.fleet.idle_worst]);
  if (S.timeline.length > TIMELINE_POINTS) S.timeline.shift();
  const t0 = S.timeline[0][0], t1 = Math.max(t0 + 1, S.timeline[S.timeline.length - 1][0]);
  const eTop = Math.max(1e-9, ...S.timeline.map((p) => p[1])), iTop = Math.max(1, ...S.timeline.map((p) => p[2]));
  const line = (i, top) => S.timeline.map((p) => `${(400 * (p[0] - t0) / (t1 - t0)).toFixed(1)},${(118 - 112 * p[i] / top).toFixed(1)}`).join(" ");
  $("tl-eci").setAttribute("points", line(1, eTop));
  $("tl-idle").setAttribute("points", line(2, iTop));
  $("tl-eci-v").textContent = fmt(frame.fleet.eci, 4);
  $("tl-idle-v").textContent = fmt(frame.fleet.idle_worst);
}

function onFrame(frame) {
  S.frame = frame;
  S.frames += 1;
  if (S.frames === 1) S.firstFrameMs = performance.now();  // page load to first live frame, read by bench_serve
  $("frames").textContent = `${S.frames} frames`;
  $("clock").textContent = `t = ${fmt(frame.t, 0)} s mission`;
  drawTargets(frame.targets);
  drawZones([...(S.geometry ? S.geometry.zones : []), ...frame.zones]);
  drawVehicles(frame.vehicles);
  drawPanel(frame.vehicles);
  drawTimeline(frame);
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : ""));
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "ok"; };
  ws.onclose = () => { $("conn").textContent = "disconnected: retrying"; $("conn").className = "bad"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") {
      $("fleet").textContent = `fleet ${msg.fleet}`;
      S.actions = msg.actions;
      if (msg.geometry) drawGeometry(msg.geometry);
    } else if (msg.type === "frame") onFrame(msg);
  };
}

// ---------------------------------------------------------------- operator actions
async function post(path, body) {
  const r = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json", ...authHeaders()}, body: JSON.stringify(body)});
  let data = {ok: false, error: `HTTP ${r.status}`};
  try { data = await r.json(); } catch (e) { /* keep the status line */ }
  return data;
}

async function act(body) {
  const preview = await post("api/preview", body);
  if (!preview.ok) { message(`refused: ${preview.error} (nothing was sent)`, "error"); return false; }
  if (!S.actions) { message("actions are disabled: gcs serve was started without --key", "error"); return false; }
  $("confirm-title").textContent = `${body.action} for ${preview.target === "all" ? "all vehicles" : "vehicle " + preview.target}:`;
  $("confirm-list").replaceChildren(...preview.affected.map((a) => {
    const li = document.createElement("li");
    li.dataset.vehicle = a.vehicle;
    li.textContent = `vehicle ${a.vehicle} ${a.does} (now: ${a.now})${a.lost ? ", LOST: may not hear it" : ""}`;
    return li;
  }));
  S.pending = body;
  $("confirm").hidden = false;
  return true;
}

async function confirmed() {
  const body = S.pending;
  S.pending = null;
  $("confirm").hidden = true;
  if (!body) return;
  const r = await post("api/action", body);
  if (r.ok) { message(`sent: ${r.message}`, "info"); if (body.action.endsWith("_add")) stopDrawing(); }
  else message(`refused: ${r.error} (nothing was sent)`, "error");
}

// ---------------------------------------------------------------- drawing a zone
function mapPoint(ev) {
  const svg = $("map"), p = svg.createSVGPoint();
  p.x = ev.clientX; p.y = ev.clientY;
  const q = p.matrixTransform(svg.getScreenCTM().inverse());
  return [Math.round(q.x * 10) / 10, Math.round(-q.y * 10) / 10];
}
function startDrawing(kind) {
  S.draw = {kind, points: []};
  $("draw-form").hidden = false;
  $("penalty-box").hidden = kind !== "threat";
  $("draw-hint").textContent = `click the corners of the ${kind === "nfz" ? "no-fly zone" : "threat"} on the map, then`;
  renderDrawing();
}
function stopDrawing() { S.draw = null; $("draw-form").hidden = true; renderDrawing(); }
function renderDrawing() {
  const layer = $("layer-draw");
  layer.replaceChildren();
  if (!S.draw) return;
  if (S.draw.points.length > 1) el("polygon", {class: "draw", points: pts(S.draw.points)}, layer);
  for (const [x, y] of S.draw.points) el("circle", {class: "draw-pt", cx: x, cy: -y, r: 4}, layer);
}
function sendDrawing() {
  const d = S.draw;
  if (!d) return;
  const body = {action: d.kind + "_add", id: $("zone-id").value, polygon: d.points, vehicle: $("zone-vehicle").value.trim() || "all"};
  if (d.kind === "threat") {
    const pen = Number($("zone-penalty").value);
    body.penalty = $("zone-penalty").value.trim() === "" || !Number.isFinite(pen) ? $("zone-penalty").value : pen;
  }
  act(body);
}

$("map").addEventListener("click", (ev) => { if (S.draw) { S.draw.points.push(mapPoint(ev)); renderDrawing(); } });
$("map").addEventListener("mousemove", (ev) => {
  if (!S.geometry) return;
  const [e, n] = mapPoint(ev);
  $("cursor").textContent = `E ${e.toFixed(0)} m, N ${n.toFixed(0)} m · ${latlon(e, n)}`;
});
$("draw-nfz").onclick = () => startDrawing("nfz");
$("draw-threat").onclick = () => startDrawing("threat");
$("draw-undo").onclick = () => { if (S.draw) { S.draw.points.pop(); renderDrawing(); } };
$("draw-cancel").onclick = stopDrawing;
$("draw-send").onclick = sendDrawing;
$("confirm-ok").onclick = confirmed;
$("confirm-cancel").onclick = () => { S.pending = null; $("confirm").hidden = true; message("cancelled: nothing was sent", "info"); };
document.addEventListener("click", (ev) => {
  const b = ev.target.closest("button[data-act]");
  if (b) act({action: b.dataset.act, vehicle: b.dataset.vehicle});
});
connect();
