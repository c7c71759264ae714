// The fleet table, the mission panel and the map legend: plain DOM, rebuilt per stream event.

import { TASK_COLORS } from "./map.js";
import { CLOSE_M, isStale, roleColor, taskState } from "./scene.js";

const $ = (id) => document.getElementById(id);
function fmt(x, digits = 1) {
  if (x === null || x === undefined) return "–";
  const text = Number(x).toFixed(digits);
  return Number(text) === 0 ? (0).toFixed(digits) : text; // no "-0.0"
}

function cell(text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  return td;
}

export function renderFleet(vehicles, mission, roles) {
  const body = $("fleet").tBodies[0];
  const rows = vehicles.map((v) => {
    const tr = document.createElement("tr");
    tr.dataset.id = v.id;
    if (isStale(v)) tr.className = "stale";
    const p = mission?.progress?.vehicles?.[v.id];
    const speed = v.velocity ? Math.hypot(...v.velocity) : null;
    const task = p ? `${p.current_task ?? "–"} (${p.phase})` : "–";
    tr.append(cell(v.id), cell(roles[v.id] ?? "–"), cell(v.mode), cell(v.armed ? "yes" : "no"),
      cell(fmt(v.position?.[2])), cell(fmt(speed)), cell(v.battery_pct ?? "–"), cell(task),
      cell(fmt(v.last_seen_s_ago)));
    return tr;
  });
  body.replaceChildren(...rows);
}

export function taskCounts(tasks) {
  const counts = Object.fromEntries(Object.keys(TASK_COLORS).map((k) => [k, 0]));
  for (const t of Object.values(tasks || {})) counts[taskState(t.status)] += 1;
  return counts;
}

function badge(el, state) {
  el.textContent = state;
  el.dataset.state = state;
}

export function renderMission(mission, controller, closest) {
  const p = mission?.progress || {};
  $("m-name").textContent = mission ? `#${mission.id} ${mission.name}` : "";
  badge($("m-state"), mission ? mission.status : "none");
  const total = p.tasks_total ?? 0;
  $("m-progress").textContent = mission ? `${p.tasks_done ?? 0} / ${total}` : "–";
  $("m-bar").max = Math.max(1, total);
  $("m-bar").value = p.tasks_done ?? 0;
  $("m-time").textContent = mission ? `${fmt(p.time_s)} s` : "–";
  $("m-method").textContent = mission?.method ?? "–";
  $("m-controller").textContent = mission?.results?.controller ?? controller ?? "–";
  const counts = taskCounts(p.tasks);
  $("m-tasks").textContent = mission
    ? Object.entries(counts).filter(([, n]) => n).map(([k, n]) => `${k} ${n}`).join(" · ") : "–";
  $("m-closest").textContent = closest
    ? `${closest[0].id} ↔ ${closest[1].id}: ${fmt(closest[2])} m` : "–";
  $("m-closest").classList.toggle("near", Boolean(closest && closest[2] < CLOSE_M));
  renderIncidents(mission ? p : null);
  renderResults(mission?.results);
}

const MAX_INCIDENTS_SHOWN = 50;
/** Near-miss incidents: the count (red when any), then one line each, newest first. */
function renderIncidents(progress) {
  const count = progress?.near_misses;
  const list = progress?.incidents || [];
  const dd = $("m-incidents");
  dd.textContent = count == null ? "–"
    : count ? `${count} (closer than ${fmt(progress.near_miss_m)} m)` : "none";
  dd.classList.toggle("near", Boolean(count));
  const items = list.slice(-MAX_INCIDENTS_SHOWN).reverse().map((inc) => {
    const li = document.createElement("li");
    li.textContent = `${fmt(inc.time_s)} s  v${inc.vehicles[0]} ↔ v${inc.vehicles[1]}  `
      + `${fmt(inc.distance_m, 2)} m  (${inc.phases.join(", ")})`;
    return li;
  });
  $("m-incident-list").replaceChildren(...items);
}

function renderResults(results) {
  const box = $("m-results");
  if (!results) { box.replaceChildren(); return; }
  const extra = Object.entries(results)
    .filter(([k, v]) => typeof v !== "object" && !["tasks_done", "tasks_total"].includes(k))
    .map(([k, v]) => `${k.replaceAll("_", " ")}: ${typeof v === "number" ? fmt(v, 2) : v}`);
  const table = document.createElement("table");
  table.innerHTML = "<thead><tr><th>vehicle</th><th>tasks</th><th>distance m</th><th>flight s</th></tr></thead>";
  const body = table.createTBody();
  for (const r of results.vehicles || []) {
    const tr = body.insertRow();
    tr.append(cell(r.vehicle_id), cell(`${r.tasks_done}/${r.tasks_assigned}`),
      cell(fmt(r.distance_m)), cell(fmt(r.flight_time_s)));
  }
  const summary = document.createElement("p");
  summary.className = "hint";
  summary.textContent = extra.join(" · ");
  box.replaceChildren(summary, table);
}

const MAX_EVENTS = 300;
export function addEvent(e) {
  const li = document.createElement("li");
  const who = [e.vehicle_id != null ? `v${e.vehicle_id}` : "", e.task_id ?? ""].filter(Boolean).join(" ");
  li.textContent = `${fmt(e.time_s)} s  ${e.kind}  ${who}  ${e.detail ?? ""}`.trim();
  const list = $("m-events");
  list.prepend(li);
  while (list.children.length > MAX_EVENTS) list.lastChild.remove();
}

function swatch(color, label, square) {
  const sw = document.createElement("span");
  sw.className = "sw";
  sw.style.background = color;
  if (square) sw.style.borderRadius = "0";
  return [sw, document.createTextNode(label)];
}

export function renderLegend(roles, vehicles) {
  const tasks = document.createElement("div");
  tasks.append("tasks:", ...Object.entries(TASK_COLORS).flatMap(([k, c]) => swatch(c, k)));
  const seen = [...new Set(vehicles.map((v) => roles[v.id] || "generic"))];
  const roleRow = document.createElement("div");
  roleRow.append("roles:", ...seen.flatMap((r) => swatch(roleColor(r), r, true)));
  $("legend").replaceChildren(tasks, roleRow);
}
