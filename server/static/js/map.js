// Top-down map of the local ENU frame (x east, y north; metres) on a plain 2-D canvas.
// Draws a "scene" (vehicles, targets, routes, close pairs) that main.js builds from the API.

export const TASK_COLORS = {
  unassigned: "#bdc1c6", pending: "#80868b", claimed: "#f29900",
  "in progress": "#1a73e8", done: "#188038", failed: "#d93025",
};
const NICE = [1, 2, 5];

function niceLength(metres) {
  const exp = Math.floor(Math.log10(metres));
  const base = 10 ** exp;
  let best = base;
  for (const n of NICE) if (n * base <= metres) best = n * base;
  return best;
}

export class MapView {
  constructor(canvas, onChange) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.onChange = onChange;
    this.scene = { vehicles: [], targets: [], routes: [], close: [], still: "", incidents: [] };
    this.layer = document.createElement("canvas"); // grid, route paths, targets: redrawn
    this.layerKey = null; //                         only when they or the view change
    this.center = [0, 0];
    this.scale = 4; // px per metre
    this.userMoved = false;
    this.markers = [];
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
    this.bindPointer();
  }

  resize() {
    const dpr = window.devicePixelRatio || 1;
    this.width = this.canvas.clientWidth;
    this.height = this.canvas.clientHeight;
    this.canvas.width = Math.max(1, Math.round(this.width * dpr));
    this.canvas.height = Math.max(1, Math.round(this.height * dpr));
    this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    this.dpr = dpr;
    this.onChange();
  }

  toScreen(x, y) {
    return [this.width / 2 + (x - this.center[0]) * this.scale,
      this.height / 2 - (y - this.center[1]) * this.scale];
  }

  toWorld(px, py) {
    return [this.center[0] + (px - this.width / 2) / this.scale,
      this.center[1] - (py - this.height / 2) / this.scale];
  }

  bindPointer() {
    let drag = null;
    this.canvas.addEventListener("pointerdown", (e) => {
      drag = [e.clientX, e.clientY];
      this.canvas.setPointerCapture(e.pointerId);
    });
    this.canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      this.center[0] -= (e.clientX - drag[0]) / this.scale;
      this.center[1] += (e.clientY - drag[1]) / this.scale;
      drag = [e.clientX, e.clientY];
      this.userMoved = true;
      this.onChange();
    });
    this.canvas.addEventListener("pointerup", () => { drag = null; });
    this.canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      const rect = this.canvas.getBoundingClientRect();
      const [px, py] = [e.clientX - rect.left, e.clientY - rect.top];
      const before = this.toWorld(px, py);
      this.scale = Math.min(200, Math.max(0.05, this.scale * Math.exp(-e.deltaY * 0.0015)));
      const after = this.toWorld(px, py);
      this.center[0] += before[0] - after[0];
      this.center[1] += before[1] - after[1];
      this.userMoved = true;
      this.onChange();
    }, { passive: false });
  }

  /** Frame every vehicle, target and route point, with a margin. */
  fit() {
    const xs = [], ys = [];
    for (const v of this.scene.vehicles) { xs.push(v.x); ys.push(v.y); }
    for (const t of this.scene.targets) { xs.push(t.x); ys.push(t.y); }
    if (!xs.length) return;
    const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
    this.center = [(x0 + x1) / 2, (y0 + y1) / 2];
    const span = Math.max((x1 - x0) / Math.max(1, this.width - 160),
      (y1 - y0) / Math.max(1, this.height - 160), 1 / 40);
    this.scale = 1 / span;
    this.userMoved = false;
    this.onChange();
  }

  setScene(scene) {
    this.scene = scene;
    this.onChange();
  }

  draw() {
    const key = `${this.scene.still}|${this.center}|${this.scale}|${this.canvas.width}x${this.canvas.height}`;
    if (key !== this.layerKey) this.drawLayer(key);
    const { ctx } = this;
    ctx.clearRect(0, 0, this.width, this.height);
    ctx.drawImage(this.layer, 0, 0, this.width, this.height);
    this.drawLegs();
    this.drawIncidents();
    this.drawClose();
    this.drawVehicles();
    this.drawScaleBar();
    this.drawNorthArrow();
  }

  /** Redraw the still layer into its own canvas, with the main context swapped in. */
  drawLayer(key) {
    this.layer.width = this.canvas.width;
    this.layer.height = this.canvas.height;
    const main = this.ctx;
    this.ctx = this.layer.getContext("2d");
    this.ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    this.drawGrid();
    this.drawRoutes();
    this.drawTargets();
    this.ctx = main;
    this.layerKey = key;
  }

  drawGrid() {
    const { ctx } = this;
    const step = niceLength(80 / this.scale);
    const [wx0, wy1] = this.toWorld(0, 0);
    const [wx1, wy0] = this.toWorld(this.width, this.height);
    ctx.lineWidth = 1;
    ctx.strokeStyle = "#eef0f2";
    ctx.beginPath();
    for (let x = Math.ceil(wx0 / step) * step; x <= wx1; x += step) {
      const [px] = this.toScreen(x, 0);
      ctx.moveTo(px, 0); ctx.lineTo(px, this.height);
    }
    for (let y = Math.ceil(wy0 / step) * step; y <= wy1; y += step) {
      const [, py] = this.toScreen(0, y);
      ctx.moveTo(0, py); ctx.lineTo(this.width, py);
    }
    ctx.stroke();
    const [ox, oy] = this.toScreen(0, 0); // home
    ctx.strokeStyle = "#9aa0a6";
    ctx.beginPath();
    ctx.moveTo(ox - 8, oy); ctx.lineTo(ox + 8, oy); ctx.moveTo(ox, oy - 8); ctx.lineTo(ox, oy + 8);
    ctx.stroke();
  }

  /** Polyline through ``points`` (world metres) on the current path. */
  trace(points, start = null) {
    const { ctx } = this;
    if (start) ctx.moveTo(...this.toScreen(...start));
    points.forEach(([x, y], i) => {
      const [px, py] = this.toScreen(x, y);
      if (i || start) ctx.lineTo(px, py); else ctx.moveTo(px, py);
    });
  }

  strokeRoutes(legs) {
    const { ctx } = this;
    ctx.lineWidth = 1.25;
    ctx.globalAlpha = 0.7;
    for (const route of this.scene.routes) {
      if (!route.path.length || (legs && !route.start)) continue;
      ctx.strokeStyle = route.color;
      ctx.setLineDash(route.dashed ? [6, 4] : []);
      ctx.beginPath();
      if (legs) this.trace([route.path[0]], route.start); else this.trace(route.path);
      ctx.stroke();
    }
    ctx.setLineDash([]);
    ctx.globalAlpha = 1;
  }

  /** Each route from its first remaining task on (still layer). */
  drawRoutes() { this.strokeRoutes(false); }

  /** Each vehicle to its first remaining task (moves with the vehicle). */
  drawLegs() { this.strokeRoutes(true); }

  drawTargets() {
    const { ctx } = this;
    const r = 5;
    const byState = new Map();
    for (const t of this.scene.targets) {
      if (!byState.has(t.state)) byState.set(t.state, []);
      byState.get(t.state).push(t);
    }
    for (const [state, targets] of byState) {
      ctx.beginPath();
      for (const t of targets) {
        const [px, py] = this.toScreen(t.x, t.y);
        ctx.moveTo(px + r, py);
        ctx.arc(px, py, r, 0, 2 * Math.PI);
      }
      ctx.fillStyle = TASK_COLORS[state] || "#80868b";
      ctx.globalAlpha = state === "unassigned" ? 0.5 : 0.9;
      ctx.fill();
    }
    ctx.globalAlpha = 1;
    if (this.scene.targets.length <= 80 || this.scale > 12) {
      ctx.fillStyle = "#5f6368";
      ctx.font = "10px system-ui, sans-serif";
      for (const t of this.scene.targets) {
        const [px, py] = this.toScreen(t.x, t.y);
        if (px > -20 && px < this.width + 20 && py > -20 && py < this.height + 20) {
          ctx.fillText(t.label, px + 7, py - 5);
        }
      }
    }
  }

  /** Near-miss incidents where they happened: a red cross in a ring, with the pair's ids. */
  drawIncidents() {
    const { ctx } = this;
    ctx.strokeStyle = "#d93025";
    ctx.fillStyle = "#d93025";
    ctx.lineWidth = 2;
    ctx.font = "11px sans-serif";
    for (const inc of this.scene.incidents || []) {
      const [x, y] = this.toScreen(inc.x, inc.y);
      ctx.beginPath();
      ctx.arc(x, y, 7, 0, 2 * Math.PI);
      ctx.moveTo(x - 4, y - 4); ctx.lineTo(x + 4, y + 4);
      ctx.moveTo(x + 4, y - 4); ctx.lineTo(x - 4, y + 4);
      ctx.stroke();
      ctx.fillText(inc.label, x + 9, y - 6);
    }
  }

  drawClose() {
    const { ctx } = this;
    ctx.strokeStyle = "#d93025";
    ctx.lineWidth = 2;
    ctx.setLineDash([4, 3]);
    ctx.beginPath();
    for (const [a, b] of this.scene.close) {
      const [ax, ay] = this.toScreen(a.x, a.y);
      const [bx, by] = this.toScreen(b.x, b.y);
      ctx.moveTo(ax, ay); ctx.lineTo(bx, by);
    }
    ctx.stroke();
    ctx.setLineDash([]);
  }

  drawVehicles() {
    const { ctx } = this;
    this.markers = [];
    ctx.lineWidth = 1.5;
    for (const v of this.scene.vehicles) {
      ctx.globalAlpha = v.stale ? 0.35 : 1;
      if (v.trail.length > 1) {
        ctx.strokeStyle = v.color;
        ctx.lineWidth = 4;
        ctx.lineCap = "round";
        ctx.globalAlpha *= 0.3;
        ctx.beginPath();
        v.trail.forEach(([x, y], i) => {
          const [px, py] = this.toScreen(x, y);
          if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py);
        });
        ctx.stroke();
        ctx.lineWidth = 1.5;
        ctx.globalAlpha = v.stale ? 0.35 : 1;
      }
      const [px, py] = this.toScreen(v.x, v.y);
      ctx.save();
      ctx.translate(px, py);
      ctx.rotate(-v.heading); // heading: radians from east, counter-clockwise (ENU)
      ctx.beginPath();
      ctx.moveTo(11, 0); ctx.lineTo(-7, 6.5); ctx.lineTo(-4, 0); ctx.lineTo(-7, -6.5);
      ctx.closePath();
      ctx.fillStyle = v.stale ? "#9aa0a6" : v.color;
      ctx.fill();
      ctx.strokeStyle = "#202124";
      ctx.lineWidth = 1;
      ctx.stroke();
      ctx.restore();
      ctx.fillStyle = "#202124";
      ctx.font = "bold 11px system-ui, sans-serif";
      ctx.fillText(String(v.id), px + 9, py + 13);
      this.markers.push({ id: v.id, x: v.x, y: v.y, px, py, heading: v.heading, stale: v.stale });
    }
    ctx.globalAlpha = 1;
  }

  drawScaleBar() {
    const { ctx } = this;
    const metres = niceLength(120 / this.scale);
    const w = metres * this.scale;
    const [x, y] = [16, this.height - 18];
    ctx.fillStyle = "rgba(255,255,255,.85)";
    ctx.fillRect(x - 6, y - 18, w + 12, 26);
    ctx.strokeStyle = "#202124";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(x, y - 5); ctx.lineTo(x, y); ctx.lineTo(x + w, y); ctx.lineTo(x + w, y - 5);
    ctx.stroke();
    ctx.fillStyle = "#202124";
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillText(`${metres} m`, x + w / 2 - 12, y - 6);
  }

  drawNorthArrow() {
    const { ctx } = this;
    const [x, y] = [this.width - 26, 40];
    ctx.fillStyle = "#202124";
    ctx.beginPath();
    ctx.moveTo(x, y - 20); ctx.lineTo(x + 8, y + 4); ctx.lineTo(x, y - 2); ctx.lineTo(x - 8, y + 4);
    ctx.closePath();
    ctx.fill();
    ctx.font = "bold 12px system-ui, sans-serif";
    ctx.fillText("N", x - 4, y + 18);
  }
}
