// The timeline of notable events; a click jumps the view to that moment.
export class Timeline {
  constructor(root, onPick) { this.root = root; this.onPick = onPick; this.items = []; }

  add(entries) {
    for (const e of entries) {
      const li = document.createElement("li");
      li.className = e.name;
      li.dataset.t = e.t;
      li.dataset.name = e.name;
      li.textContent = `+${e.t.toFixed(1)} s  ${e.text}`;
      li.addEventListener("click", () => this.onPick(e.t));
      this.root.appendChild(li);
      this.items.push(li);
    }
  }

  mark(t) {
    for (const li of this.items) li.className = `${li.dataset.name} ${Number(li.dataset.t) <= t ? "past" : "future"}`;
  }
}
