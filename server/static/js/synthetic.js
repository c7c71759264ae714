// A synthetic fleet and mission (`?synthetic=VxW`, e.g. 50x500) drawn without a server stream,
// to measure the map's frame time: vehicles move every frame, so every frame is a full redraw.

function rng(seed) {
  let s = seed >>> 0;
  return () => ((s = (s * 1664525 + 1013904223) >>> 0) / 2 ** 32);
}

const STATUSES = ["pending", "active", "holding", "done", "failed", "unassigned", "waiting"];

export function syntheticState(nVehicles, nWaypoints, seed = 0) {
  const rand = rng(seed);
  const tasks = {};
  const routes = Array.from({ length: nVehicles }, (_, k) => ({ vehicle_id: k + 1, tasks: [] }));
  for (let i = 0; i < nWaypoints; i++) {
    const id = `wp${i + 1}/0`;
    const position = [(rand() - 0.5) * 400, (rand() - 0.5) * 400, 10];
    const vehicle = (i % nVehicles) + 1;
    tasks[id] = { task_id: id, target_id: `wp${i + 1}`, position, vehicle_id: vehicle,
      status: STATUSES[Math.floor(rand() * STATUSES.length)] };
    routes[vehicle - 1].tasks.push({ task_id: id, position });
  }
  const roles = {};
  const vehicles = routes.map((r, k) => {
    roles[r.vehicle_id] = ["scout", "strike", "assess"][k % 3];
    return { id: r.vehicle_id, mode: "GUIDED", armed: true, connected: true, battery_pct: 80,
      last_seen_s_ago: 0.05, position: [(rand() - 0.5) * 300, (rand() - 0.5) * 300, 10],
      velocity: [0, 0, 0] };
  });
  // One near-miss incident per ten vehicles, between neighbouring ids, where the first was.
  const incidents = Array.from({ length: Math.floor(nVehicles / 10) }, (_, k) => ({
    time_s: 10 * (k + 1), vehicles: [10 * k + 1, 10 * k + 2], distance_m: 1.2,
    phases: ["flying", "flying"], position: vehicles[10 * k].position,
  }));
  const mission = { id: 0, name: `synthetic ${nVehicles}x${nWaypoints}`, status: "running",
    method: "synthetic", roles, results: null,
    progress: { tasks, tasks_done: 0, tasks_total: nWaypoints, time_s: 0, vehicles: {},
      near_misses: incidents.length, near_miss_m: 1.5, incidents } };
  return { vehicles, mission, plan: { routes }, roles };
}

/** Move every vehicle along a circle: dt [s] of simulated time per frame. */
export function stepSynthetic(state, dt) {
  for (const v of state.vehicles) {
    const [x, y, z] = v.position;
    const w = 0.2 + (v.id % 5) * 0.05;
    v.velocity = [-y * w, x * w, 0];
    v.position = [x + v.velocity[0] * dt, y + v.velocity[1] * dt, z];
  }
}
