// What the map draws, built from what the API serves: the fleet, the followed mission's
// progress and plan, or a plan preview that has not flown yet.

const PALETTE = ["#e37400", "#9334e6", "#12b5cb", "#d01884", "#1a73e8", "#795548", "#827717"];
const roleIndex = new Map();
const TRAIL_M = 25; // a short trail: the last 25 m flown, not the whole track
export const CLOSE_M = 3.0; // two airborne vehicles nearer than this are drawn joined in red

const GENERIC = "#5f6368";

export function roleColor(role) {
  const key = role || "generic";
  if (key === "generic") return GENERIC;
  if (!roleIndex.has(key)) roleIndex.set(key, roleIndex.size);
  return PALETTE[roleIndex.get(key) % PALETTE.length];
}

/** The task states from the executor's task status. */
export function taskState(status) {
  return {
    active: "claimed", waiting: "claimed", holding: "in progress",
    done: "done", failed: "failed", unassigned: "unassigned",
  }[status] || "pending";
}

function targetState(states) {
  if (states.includes("failed")) return "failed";
  if (states.every((s) => s === "done")) return "done";
  if (states.includes("in progress")) return "in progress";
  if (states.includes("claimed")) return "claimed";
  if (states.every((s) => s === "unassigned")) return "unassigned";
  return "pending";
}

function trimTrail(trail) {
  let length = 0;
  for (let i = trail.length - 1; i > 0; i--) {
    length += Math.hypot(trail[i][0] - trail[i - 1][0], trail[i][1] - trail[i - 1][1]);
    if (length > TRAIL_M) { trail.splice(0, i - 1); return; }
  }
}

/** Per-vehicle trail and heading memory, fed once per stream event. */
export class Tracks {
  constructor() { this.trails = new Map(); this.headings = new Map(); }

  update(vehicles) {
    for (const v of vehicles) {
      if (!v.position) continue;
      const [x, y] = v.position;
      const trail = this.trails.get(v.id) || [];
      const last = trail[trail.length - 1];
      if (!last || Math.hypot(x - last[0], y - last[1]) > 0.2) trail.push([x, y]);
      trimTrail(trail);
      this.trails.set(v.id, trail);
      const [vx, vy] = v.velocity || [0, 0];
      if (Math.hypot(vx, vy) > 0.3) this.headings.set(v.id, Math.atan2(vy, vx));
    }
  }
}

function previewTargets(mission, plan) {
  const unassigned = new Set(plan.unassigned || []);
  const targets = [...(mission.targets || [])];
  (mission.waypoints || []).forEach((p, i) => targets.push({ id: `wp${i + 1}`, position: p, tasks: [{}] }));
  return targets.map((t) => {
    const states = (t.tasks || [{}]).map((_, k) => (unassigned.has(`${t.id}/${k}`) ? "unassigned" : "pending"));
    return { id: t.id, label: t.id, x: t.position[0], y: t.position[1], state: targetState(states) };
  });
}

function liveTargets(tasks) {
  const byTarget = new Map();
  for (const t of Object.values(tasks)) {
    if (!byTarget.has(t.target_id)) byTarget.set(t.target_id, { pos: t.position, states: [] });
    byTarget.get(t.target_id).states.push(taskState(t.status));
  }
  return [...byTarget].map(([id, { pos, states }]) => ({
    id, label: id, x: pos[0], y: pos[1], state: targetState(states),
  }));
}

function routes(plan, where, tasks, roles, dashed) {
  return (plan?.routes || []).map((r) => {
    const rest = r.tasks.filter((t) => !tasks || tasks[t.task_id]?.status !== "done");
    const path = rest.map((t) => [t.position[0], t.position[1]]);
    const start = where.get(r.vehicle_id) || null;
    return { color: roleColor(roles[r.vehicle_id]), start, path, dashed };
  });
}

function closePairs(vehicles) {
  const flying = vehicles.filter((v) => !v.stale && v.z > 1.0);
  const pairs = [];
  let closest = null;
  for (let i = 0; i < flying.length; i++) {
    for (let j = i + 1; j < flying.length; j++) {
      const [a, b] = [flying[i], flying[j]];
      const d = Math.hypot(a.x - b.x, a.y - b.y, a.z - b.z);
      if (d < CLOSE_M) pairs.push([a, b, d]);
      if (!closest || d < closest[2]) closest = [a, b, d];
    }
  }
  return { pairs, closest };
}

const ids = new WeakMap();
function identity(object) {
  if (!object) return 0;
  if (!ids.has(object)) ids.set(object, ids.size + 1);
  return ids.get(object);
}

/**
 * Everything the map and the panels need from one state of the page. ``still`` changes only
 * when targets or routes do (not when vehicles move), so the map can keep that layer drawn.
 */
export function buildScene({ vehicles, mission, plan, preview, roles }, tracks) {
  const vs = vehicles.filter((v) => v.position).map((v) => ({
    id: v.id, x: v.position[0], y: v.position[1], z: v.position[2],
    heading: tracks.headings.get(v.id) ?? Math.PI / 2,
    role: roles[v.id], color: roleColor(roles[v.id]), stale: isStale(v),
    trail: tracks.trails.get(v.id) || [],
  }));
  const where = new Map(vs.map((v) => [v.id, [v.x, v.y]]));
  let targets = [];
  let lines = [];
  if (preview) {
    for (const v of preview.mission.vehicles || []) {
      if (!where.has(v.id) && v.position) where.set(v.id, [v.position[0], v.position[1]]);
    }
    targets = previewTargets(preview.mission, preview.plan);
    lines = routes(preview.plan, where, null, roles, true);
  } else if (mission?.progress?.tasks) {
    targets = liveTargets(mission.progress.tasks);
    lines = routes(plan, where, mission.progress.tasks, roles, false);
  }
  const { pairs, closest } = closePairs(vs);
  const source = preview ? identity(preview) : `${mission?.id}:${identity(plan)}`;
  const still = [source, targets.map((t) => t.state[0]).join(""),
    lines.map((l) => `${l.color}${l.path.length}`).join()].join("|");
  const incidents = preview ? [] : (mission?.progress?.incidents || [])
    .map((inc) => ({ x: inc.position[0], y: inc.position[1], label: `${inc.vehicles.join("-")}` }));
  return { vehicles: vs, targets, routes: lines, close: pairs, closest, still, incidents };
}

export function isStale(v) {
  return !v.connected || v.last_seen_s_ago > 2.0;
}
