// Wiring: one live stream (GET /live) feeds the map, the fleet table and the mission panel;
// the mission's plan and events come from GET /missions/{id} and its event stream.

import { API, follow, getJSON, missionActions, request } from "./api.js";
import { MapView } from "./map.js";
import { addEvent, renderFleet, renderLegend, renderMission, taskCounts } from "./panels.js";
import { Tracks, buildScene } from "./scene.js";
import { initSubmit } from "./submit.js";
import { stepSynthetic, syntheticState } from "./synthetic.js";

const $ = (id) => document.getElementById(id);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const STREAM_HZ = 4;

const state = { vehicles: [], mission: null, plan: null, preview: null, roles: {}, controller: null };
const tracks = new Tracks();
let scene = null;
let dirty = true;
const map = new MapView($("map"), () => { dirty = true; });
let planFor = null;
let selected = null;
let streamAbort = null;
let eventsAbort = null;
let actions = [];
let fitted = false;

function roles() {
  return { ...(state.mission?.roles || {}), ...(state.preview ? rolesOf(state.preview.mission) : {}) };
}

function rolesOf(mission) {
  return Object.fromEntries((mission.vehicles || []).map((v) => [v.id, v.role || "generic"]));
}

function refresh() {
  state.roles = roles();
  scene = buildScene(state, tracks);
  map.setScene(scene);
  if (!fitted && scene.vehicles.length + scene.targets.length > 0 && !map.userMoved) {
    map.fit();
    fitted = true;
  }
}

function renderPanels() {
  renderFleet(state.vehicles, state.mission, state.roles);
  renderMission(state.mission, state.controller, scene?.closest);
  renderLegend(state.roles, state.vehicles);
  renderActions();
}

function onLive(payload) {
  setLink("live");
  state.vehicles = payload.vehicles;
  state.mission = payload.mission;
  state.controller = payload.controller;
  tracks.update(payload.vehicles);
  if (state.mission && state.mission.id !== planFor) followMission(state.mission.id);
  refresh();
  renderPanels();
}

async function followMission(id) {
  planFor = id;
  state.plan = null;
  fitted = false;
  eventsAbort?.abort();
  eventsAbort = new AbortController();
  $("m-events").replaceChildren();
  refreshMissionList();
  try {
    state.plan = (await getJSON(`${API}/missions/${id}`)).plan;
    refresh();
    await follow(`${API}/missions/${id}/events?follow=true`, addEvent, eventsAbort.signal);
  } catch (err) {
    if (err.name !== "AbortError") console.warn("mission", id, err);
  }
}

function setLink(text) {
  $("link-state").textContent = text;
  $("link-state").dataset.state = text;
}

async function streamLoop() {
  for (;;) {
    streamAbort = new AbortController();
    const which = selected ? `&mission_id=${selected}` : "";
    try {
      await follow(`${API}/live?hz=${STREAM_HZ}${which}`, onLive, streamAbort.signal);
    } catch (err) {
      if (err.name === "AbortError") continue; // switched mission: reconnect at once
      setLink("offline");
    }
    await sleep(1000);
  }
}

async function refreshMissionList() {
  try {
    const missions = await getJSON(`${API}/missions`);
    const select = $("mission-select");
    const keep = select.value;
    select.replaceChildren(new Option("newest (follow)", ""),
      ...missions.map((m) => new Option(`#${m.id} ${m.name} (${m.status})`, String(m.id))));
    select.value = keep;
  } catch (err) { console.warn("missions", err); }
}

function renderActions() {
  const box = $("m-actions");
  const m = state.mission;
  box.replaceChildren(...actions.map((a) => {
    const b = document.createElement("button");
    b.type = "button";
    b.textContent = a;
    b.disabled = !m || !["running", "paused"].includes(m.status);
    b.addEventListener("click", () => request(`${API}/missions/${m.id}/${a}`, { method: "POST" }));
    return b;
  }));
}

/**
 * Draw on animation frames when something changed. Returns measureFrames(n): the next n
 * drawn frames' work (update + draw), draw alone and interval between frames [ms].
 */
function frameLoop(step) {
  let frame = 0;
  let last = null;
  let recorder = null;
  const loop = (now) => {
    const t0 = performance.now();
    if (step) step(frame);
    const t1 = performance.now();
    const drew = dirty;
    if (dirty) { dirty = false; map.draw(); }
    const t2 = performance.now();
    frame += 1;
    if (recorder && drew) recorder(t2 - t0, t2 - t1, last === null ? null : now - last);
    last = now;
    requestAnimationFrame(loop);
  };
  requestAnimationFrame(loop);
  return (n) => new Promise((resolve) => {
    const work = [], draw = [], interval = [];
    recorder = (w, d, i) => {
      work.push(w);
      draw.push(d);
      if (i !== null) interval.push(i);
      if (work.length < n) return;
      recorder = null;
      resolve({ frames: n, work_ms: stats(work), draw_ms: stats(draw), interval_ms: stats(interval) });
    };
  });
}

function stats(xs) {
  const s = [...xs].sort((a, b) => a - b);
  const q = (p) => s[Math.min(s.length - 1, Math.floor(p * s.length))];
  return { median: q(0.5), p95: q(0.95), max: s[s.length - 1] };
}

function synthetic(spec) {
  const [nv, nw] = spec.split("x").map(Number);
  Object.assign(state, syntheticState(nv, nw));
  setLink("synthetic");
  return (frame) => {
    stepSynthetic(state, 1 / 60);
    tracks.update(state.vehicles);
    refresh();
    if (frame % 15 === 0) renderPanels();
  };
}

async function main() {
  const params = new URLSearchParams(location.search);
  const spec = params.get("synthetic");
  const measure = frameLoop(spec ? synthetic(spec) : null);
  $("fit").addEventListener("click", () => map.fit());
  $("mission-select").addEventListener("change", (e) => {
    selected = e.target.value || null;
    streamAbort?.abort();
  });
  window.swarmView = {
    measureFrames: measure,
    markers: () => map.markers.map((m) => ({ ...m })),
    taskCounts: () => taskCounts(state.mission?.progress?.tasks),
    routes: () => (scene?.routes || []).filter((r) => r.path.length >= 1).length,
    targets: () => (scene?.targets || []).length,
    incidents: () => (scene?.incidents || []).length,
    ready: false,
  };
  if (spec) { window.swarmView.ready = true; return; }
  const [allocators] = await Promise.all([
    getJSON(`${API}/allocators`),
    missionActions().then((a) => { actions = a; }).catch(() => { actions = []; }),
  ]);
  initSubmit(allocators, (preview) => {
    state.preview = preview;
    fitted = false;
    refresh();
    renderPanels();
  }, () => {
    $("mission-select").value = "";
    if (selected) { selected = null; streamAbort?.abort(); }
  });
  refreshMissionList();
  window.swarmView.ready = true;
  streamLoop();
}

main();
