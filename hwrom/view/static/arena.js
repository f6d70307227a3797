// The map: walls, obstacles, goals, evaders, capture rings and robots (heading, team colour, leader mark).
const NS = "http://www.w3.org/2000/svg";

function el(name, attrs, parent) {
  const e = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

export function teamColour(meta, team, order) {
  const i = order.indexOf(team);
  return i < 0 ? meta.idle : meta.palette[i % meta.palette.length];
}

export class Arena {
  constructor(svg, meta) {
    const a = meta.arena;
    this.meta = meta;
    svg.setAttribute("viewBox", `-0.5 -0.5 ${a.width + 1} ${a.height + 1}`);
    // y grows upwards in the world, downwards in SVG
    this.root = el("g", { transform: `translate(0 ${a.height}) scale(1 -1)` }, svg);
    el("rect", { x: 0, y: 0, width: a.width, height: a.height, fill: "none", stroke: "#333", "stroke-width": 0.15 }, this.root);
    for (const o of a.obstacles || []) {
      if (o.shape === "circle") el("circle", { cx: o.x, cy: o.y, r: o.r, fill: "#777" }, this.root);
      else el("rect", { x: o.x - o.w / 2, y: o.y - o.h / 2, width: o.w, height: o.h, fill: "#777" }, this.root);
    }
    for (const g of a.goals || []) el("circle", { cx: g.x, cy: g.y, r: 0.4, fill: "none", stroke: "#444", "stroke-width": 0.12, class: "goal" }, this.root);
    this.rings = el("g", {}, this.root);
    this.bodies = el("g", {}, this.root);
    this.shapes = new Map();
  }

  body(b) {
    let g = this.shapes.get(b.id);
    if (g) return g;
    g = el("g", { class: b.kind, "data-id": b.id }, this.bodies);
    const turn = el("g", { class: "turn" }, g);  // rotated by the heading; the label is not
    if (b.kind === "robot") {
      el("circle", { r: 0.4, class: "disc" }, turn);
      el("line", { x1: 0, y1: 0, x2: 0.75, y2: 0, stroke: "#000", "stroke-width": 0.1 }, turn);
    } else if (b.kind === "evader") {
      el("circle", { r: 0.35, fill: "#111", class: "disc" }, turn);
    } else {
      el("rect", { x: -0.5, y: -0.5, width: 1, height: 1, fill: "#a0522d", class: "disc" }, turn);
    }
    const label = el("text", { "font-size": 0.6, transform: "scale(1 -1)", x: 0.45, y: -0.45 }, g);
    label.textContent = b.id;
    this.shapes.set(b.id, g);
    return g;
  }

  draw(state) {
    const seen = new Set();
    const where = new Map(state.bodies.map((b) => [b.id, b]));
    for (const b of state.bodies) {
      seen.add(b.id);
      const g = this.body(b);
      const deg = (b.heading * 180) / Math.PI;
      g.setAttribute("transform", `translate(${b.x} ${b.y})`);
      g.querySelector(".turn").setAttribute("transform", `rotate(${deg})`);
      for (const [k, v] of [["x", b.x], ["y", b.y], ["team", b.team || ""], ["leader", b.leader || ""],
                            ["dead", b.dead], ["captured", b.captured]]) g.dataset[k] = v;
      const disc = g.querySelector(".disc");
      if (b.kind === "robot") {
        const colour = b.dead ? "#ddd" : teamColour(this.meta, b.team, state.team_order);
        disc.setAttribute("fill", colour);
        disc.setAttribute("stroke", b.leader ? "#000" : colour);
        disc.setAttribute("stroke-width", b.leader === "society" ? 0.22 : b.leader ? 0.12 : 0.02);
        disc.setAttribute("r", b.leader ? 0.5 : 0.4);
        if (b.dead) { disc.setAttribute("stroke", this.meta.fault_colour); disc.setAttribute("stroke-width", 0.12); }
      } else if (b.kind === "evader") {
        disc.setAttribute("fill", b.captured ? "#fff" : "#111");
        disc.setAttribute("stroke", "#111");
        disc.setAttribute("stroke-width", 0.12);
      }
    }
    for (const [id, g] of this.shapes) g.style.display = seen.has(id) ? "" : "none";
    this.rings.replaceChildren();
    for (const ring of state.rings) {
      const e = where.get(ring.target);
      if (!e) continue;
      el("circle", { cx: e.x, cy: e.y, r: this.meta.arena.capture_radius, fill: "none", class: "ring",
                     stroke: teamColour(this.meta, ring.team, state.team_order), "stroke-width": 0.1,
                     "stroke-dasharray": "0.4 0.25", "data-team": ring.team }, this.rings);
    }
  }
}
