// The organisation tree, updated in place: one element per node id, its text and tasks refreshed.
import { teamColour } from "./arena.js";

function fmt(x) { return x === null || x === undefined ? "-" : Number(x).toFixed(2); }

export class Tree {
  constructor(root, meta) { this.root = root; this.meta = meta; this.nodes = new Map(); }

  nodeEl(id) {
    let n = this.nodes.get(id);
    if (!n) {
      n = document.createElement("div");
      n.className = "node";
      n.dataset.id = id;
      n.innerHTML = '<div class="head"></div><div class="members"></div><div class="tasks"></div><div class="kids"></div>';
      this.nodes.set(id, n);
    }
    return n;
  }

  fill(node, parentEl, state, seen) {
    seen.add(node.id);
    const n = this.nodeEl(node.id);
    if (n.parentElement !== parentEl) parentEl.appendChild(n);
    const team = node.level === 0 ? null : node.id;
    n.style.setProperty("--team", node.level === 0 ? "#24292e" : teamColour(this.meta, team, state.team_order));
    Object.assign(n.dataset, { leader: node.leader || "", term: node.term, level: node.level, state: node.state });
    const name = node.level === 0 ? "society" : node.id;
    n.querySelector(".head").textContent =
      `${name} · level ${node.level} · leader ${node.leader || "-"} · term ${node.term} · ${node.state}` +
      ` · income ${fmt(node.income)} · paid ${fmt(node.paid)}`;
    n.querySelector(".members").textContent = `members: ${node.members.join(", ") || "-"}`;
    const tasks = n.querySelector(".tasks");
    tasks.replaceChildren(...node.tasks.map((t) => {
      const d = document.createElement("div");
      d.className = `task ${t.state}`;
      d.dataset.id = t.id;
      d.textContent = `${t.id}: ${t.holder || "-"} ${t.state} price ${fmt(t.price)}`;
      return d;
    }));
    const kids = n.querySelector(".kids");
    for (const c of node.children) this.fill(c, kids, state, seen);
  }

  draw(state) {
    const seen = new Set();
    this.fill(state.tree, this.root, state, seen);
    for (const [id, n] of this.nodes) if (!seen.has(id)) { n.remove(); this.nodes.delete(id); }
  }
}
