// The page's controller: live states pushed by the server (SSE), or a finished run played back.
import { Arena } from "./arena.js";
import { Tree } from "./tree.js";
import { Timeline } from "./timeline.js";

const $ = (id) => document.getElementById(id);
const view = { shown: null, t: 0, duration: 0, following: false, playing: false, inFlight: false };
window.hwromView = view;

async function getJSON(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: ${r.status}`);
  return r.json();
}

function main(meta) {
  $("title").textContent = meta.arena.name || meta.run_dir;
  const arena = new Arena($("arena"), meta);
  const tree = new Tree($("tree"), meta);
  const timeline = new Timeline($("timeline"), (t) => seek(t));
  const slider = $("slider");

  function show(state) {
    view.shown = state;
    view.t = state.t;
    view.duration = Math.max(view.duration, state.duration);
    slider.max = view.duration;
    slider.value = state.t;
    arena.draw(state);
    tree.draw(state);
    timeline.mark(state.t);
    $("clock").textContent = `+${state.t.toFixed(1)} s / ${view.duration.toFixed(1)} s`;
    $("society").textContent = `society leader ${state.society.leader || "-"} term ${state.society.term}`;
    document.body.dataset.t = state.t;
    if (meta.allow_faults && !$("fault-robot").options.length) fillRobots(state);
  }

  async function fetchAt(t) {
    if (view.inFlight) return;
    view.inFlight = true;
    try { show(await getJSON(`/api/state?t=${t}`)); } finally { view.inFlight = false; }
  }

  function seek(t) {
    setFollowing(false);
    view.t = t;
    fetchAt(t);
  }
  view.seek = seek;

  function setFollowing(on) {
    view.following = on && meta.live;
    $("follow").hidden = !meta.live || view.following;
    $("mode").textContent = view.following ? "live" : meta.live ? "live run, looking back" : "finished run";
  }

  slider.addEventListener("input", () => seek(Number(slider.value)));
  $("follow").addEventListener("click", () => setFollowing(true));
  $("play").addEventListener("click", () => {
    view.playing = !view.playing;
    $("play").textContent = view.playing ? "pause" : "play";
    if (view.playing) { setFollowing(false); if (view.t >= view.duration) view.t = 0; tick(performance.now()); }
  });

  let last = 0;
  function tick(now) {
    if (!view.playing) return;
    const dt = last ? (now - last) / 1000 : 0;
    last = now;
    view.t = Math.min(view.duration, view.t + dt * Number($("speed").value));
    fetchAt(view.t);
    if (view.t >= view.duration) { view.playing = false; $("play").textContent = "play"; last = 0; return; }
    requestAnimationFrame(tick);
  }

  if (meta.allow_faults) setupFaults(meta);
  setFollowing(true);
  if (meta.live) {
    const es = new EventSource("/api/stream");
    es.onmessage = (msg) => {
      const m = JSON.parse(msg.data);
      timeline.add(m.timeline);
      view.duration = Math.max(view.duration, m.state.duration);
      slider.max = view.duration;
      if (view.following) show(m.state);
      if (!m.live) { meta.live = false; es.close(); setFollowing(false); }
    };
  } else {
    getJSON("/api/timeline").then((entries) => timeline.add(entries));
    getJSON("/api/state").then(show);
  }
}

function fillRobots(state) {
  const ids = state.bodies.filter((b) => b.kind === "robot").map((b) => b.id);
  $("fault-robot").replaceChildren(...ids.map((r) => new Option(r, r)));
}

function setupFaults(meta) {
  const form = $("faults");
  form.hidden = false;
  for (const a of meta.faults) $("fault-action").add(new Option(a, a));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const body = { action: $("fault-action").value, robot: $("fault-robot").value };
    const r = await fetch("/api/fault", { method: "POST", body: JSON.stringify(body),
      headers: { "Content-Type": "application/json", "X-HWROM-Token": meta.token } });
    const answer = await r.json();
    $("fault-result").textContent = answer.message || answer.error;
  });
}

getJSON("/api/meta").then(main);
