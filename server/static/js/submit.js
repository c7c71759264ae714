// Submission: paste, drop or pick a mission JSON, plan it (POST /plans) to preview it on the
// map with its metrics, then fly it (POST /missions). The server's errors are shown as given.

import { API, describeError, request } from "./api.js";

const $ = (id) => document.getElementById(id);

function showError(text) {
  const box = $("submit-error");
  box.textContent = text;
  box.hidden = !text;
}

function parseMission() {
  try {
    return JSON.parse($("mission-json").value);
  } catch (err) {
    showError(`not valid JSON: ${err.message}`);
    return null;
  }
}

function query() {
  const params = new URLSearchParams({ method: $("allocator").value, seed: $("seed").value || "0" });
  return params.toString();
}

async function post(path, mission) {
  const reply = await request(`${API}/${path}?${query()}`, {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(mission),
  });
  let body = null;
  try { body = await reply.json(); } catch { body = null; }
  if (!reply.ok) throw new Error(describeError(reply.status, body));
  return body;
}

function renderMetrics(plan) {
  const box = $("plan-metrics");
  if (!plan) { box.replaceChildren(); return; }
  const table = document.createElement("table");
  const body = table.createTBody();
  const rows = { method: plan.method, ...plan.metrics };
  for (const [k, v] of Object.entries(rows)) {
    const tr = body.insertRow();
    tr.insertCell().textContent = k.replaceAll("_", " ");
    tr.insertCell().textContent = typeof v === "number" ? String(Math.round(v * 1000) / 1000) : String(v);
  }
  for (const [task, why] of Object.entries(plan.undone || {})) {
    const tr = body.insertRow();
    tr.insertCell().textContent = `not done: ${task}`;
    tr.insertCell().textContent = why;
  }
  const title = document.createElement("h3");
  title.textContent = "Plan preview (dashed on the map)";
  box.replaceChildren(title, table);
}

/** Wire the panel; onPreview(preview | null) shows or clears a plan, onFlown(id) follows it. */
export function initSubmit(allocators, onPreview, onFlown) {
  const select = $("allocator");
  select.replaceChildren(...allocators.map((name) => new Option(name, name, false, name === "hungarian")));
  const text = $("mission-json");
  const invalidate = () => { $("fly-btn").disabled = true; renderMetrics(null); onPreview(null); };
  text.addEventListener("input", invalidate);
  select.addEventListener("change", invalidate);
  text.addEventListener("dragover", (e) => { e.preventDefault(); text.classList.add("drop"); });
  text.addEventListener("dragleave", () => text.classList.remove("drop"));
  text.addEventListener("drop", async (e) => {
    e.preventDefault();
    text.classList.remove("drop");
    const file = e.dataTransfer.files[0];
    if (file) { text.value = await file.text(); invalidate(); }
  });
  $("mission-file").addEventListener("change", async (e) => {
    const file = e.target.files[0];
    if (file) { text.value = await file.text(); invalidate(); }
  });
  $("clear-btn").addEventListener("click", invalidate);
  $("plan-btn").addEventListener("click", async () => {
    showError("");
    const mission = parseMission();
    if (!mission) return;
    try {
      const plan = await post("plans", mission);
      renderMetrics(plan);
      onPreview({ mission, plan });
      $("fly-btn").disabled = false;
    } catch (err) { showError(err.message); }
  });
  $("fly-btn").addEventListener("click", async () => {
    showError("");
    const mission = parseMission();
    if (!mission) return;
    $("fly-btn").disabled = true;
    try {
      const created = await post("missions", mission);
      renderMetrics(null);
      onPreview(null);
      onFlown(created.id, mission);
    } catch (err) { showError(err.message); $("fly-btn").disabled = false; }
  });
}
