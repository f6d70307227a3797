"""A client of a running society: submit tasks, follow their status, read the organisation."""

from __future__ import annotations

import itertools
import json
import logging
import math
import queue
import time
from dataclasses import dataclass, field

from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming, NetConfig, Transport
from robot_agent.kinds import kind_of
from schemas import (OrgNode, RemoteInputError, Task, TaskCancel, TaskStatus, TaskSubmit, WorldEvent, WorldSnapshot,
                     decode, encode)
from schemas.scenario import WorldSpec

log = logging.getLogger("hwrom.client")

FINAL_STATES = {"done", "failed"}


@dataclass
class TaskTrack:
    """What a client knows of one task it submitted. Times are seconds since the client started."""

    task: Task
    accepted: bool = False
    rejected: str | None = None
    state: str = "submitted"
    robot: str | None = None
    price: float | None = None
    reason: str = ""
    times: dict[str, float] = field(default_factory=dict)
    last_submit: float = -1e9

    @property
    def final(self) -> bool:
        return self.rejected is not None or self.state in FINAL_STATES


class TaskRefused(ValueError):
    """A task refused before it was sent; the message names the field (``params.x, params.y: ...``)."""


PUMP_MAX = 10_000  #: messages one pump handles at most
WORLD_ASK_EVERY_S = 5.0  #: s, how often a client without a world's spec asks for it again


class SocietyClient:
    """Submits tasks (at least once, idempotent by task id) and tracks their status.

    Submissions are repeated every ``resubmit_s`` until accepted, and again while
    a task is unfinished and its manager's term changes, so a leader change
    never silently loses a task.
    """

    def __init__(self, transport: Transport, keys: Keys, client_id: str, resubmit_s: float = 0.5,
                 refresh_s: float = 2.0) -> None:
        self.t = transport
        self.keys = keys
        self.id = client_id
        self.resubmit_s = resubmit_s
        self.refresh_s = refresh_s  #: an accepted, unfinished task is submitted again this often (idempotent)
        self.t0 = time.monotonic()
        self.tracks: dict[str, TaskTrack] = {}  #: submitted by this client
        self.discovered: dict[str, TaskTrack] = {}  #: raised by the robots themselves
        self.statuses: list[tuple[float, TaskStatus]] = []
        self.world_events: list[WorldEvent] = []
        self.snapshot: WorldSnapshot | None = None
        self.leader: str | None = None
        self.term = 0
        self.malformed = 0
        self.refusals: dict[str, str] = {}  #: task id -> why the leader refused a request of ours (a cancel)
        self._ids = itertools.count(1)
        self._world_spec: WorldSpec | None = None
        self._world_asked = -math.inf
        transport.subscribe(keys.inbox(client_id), "reply")
        transport.subscribe(keys.status, "status")
        transport.subscribe(keys.snapshot, "world")
        transport.subscribe(keys.world_events, "world")

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    # --- waiting ------------------------------------------------------------------
    def alive_robots(self) -> list[str]:
        return sorted(Keys.last_segment(k) for k in self.t.alive_now(self.keys.alive_all))

    def wait_for(self, predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
        """Pump messages until ``predicate()`` holds or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            self.pump(poll_s)

    def world_up(self) -> bool:
        return bool(self.t.alive_now(self.keys.world_alive, timeout_s=0.5))

    def world_spec(self, timeout_s: float = 1.0) -> WorldSpec | None:
        """The running world's walls, obstacles and boxes (kept once known); None while no world answers
        (asked again at most every ``WORLD_ASK_EVERY_S``)."""
        if self._world_spec is None and self.elapsed() - self._world_asked >= WORLD_ASK_EVERY_S:
            self._world_asked = self.elapsed()
            for key, data in self.t.get(self.keys.world_spec, timeout_s=timeout_s):
                try:
                    self._world_spec = WorldSpec.model_validate_json(data)
                    break
                except ValueError as exc:
                    log.warning("bad world spec from %s: %s", key, exc)
        return self._world_spec

    # --- tasks ------------------------------------------------------------------------
    def check(self, task: Task) -> None:
        """Check ``task`` before it is submitted: its kind's params, and every place it sends a robot or
        a body against the running world's walls and obstacles (skipped when no world answers).

        Raises:
            TaskRefused: ``params...: <why>``, naming the field.
        """
        from .geometry import check_task

        try:
            kind_of(task).params(task)
            world = self.world_spec()
            if world is not None:
                check_task(task, world)
        except KeyError as exc:
            raise TaskRefused(f"kind: {exc.args[0]}") from None
        except ValueError as exc:
            raise TaskRefused(str(exc).split(": ", 1)[-1] if str(exc).startswith(f"{task.kind} task") else str(exc)) \
                from None

    def submit(self, task: Task, check: bool = True) -> TaskTrack:
        """Submit ``task`` (again: harmless, by its id) and follow it.

        Raises:
            TaskRefused: with ``check``, a task the society could not do (:meth:`check`); nothing is sent.
        """
        if check and task.id not in self.tracks:
            self.check(task)
        track = self.tracks.setdefault(task.id, TaskTrack(task))
        self._send_submit(track)
        return track

    def _send_submit(self, track: TaskTrack) -> None:
        msg = TaskSubmit(msg_id=f"{self.id}:{next(self._ids)}", sender=self.id, task=track.task)
        # the first submission goes to the leader we know, if any (one robot process wakes for it, not every
        # one); a repeated one (no answer in resubmit_s, a new leader, a refresh) to every robot
        first = track.last_submit < 0 and self.leader is not None
        self.t.put(self.keys.inbox(self.leader) if first else self.keys.submit, encode(msg))
        track.last_submit = self.elapsed()

    def cancel(self, task_id: str, reason: str = "") -> None:
        """Ask the society leader to cancel ``task_id`` (send again until its status says failed, or
        :attr:`refusals` says why not)."""
        msg = TaskCancel(msg_id=f"{self.id}:{next(self._ids)}", sender=self.id, task_id=task_id, reason=reason)
        self.t.put(self.keys.submit, encode(msg))

    def leader_tasks(self, timeout_s: float = 2.0) -> tuple[str | None, list[dict] | None]:
        """The society's tasks as its leader lists them in its stats (the leader of the highest term that
        answered), or (None, None) when no leader answered."""
        best: tuple[int, str, list] | None = None
        for rid, st in self.stats(timeout_s).items():
            tasks = st.get("tasks")
            if isinstance(tasks, list) and (best is None or st.get("term", 0) > best[0]):
                best = (int(st.get("term", 0)), rid, tasks)
        return (best[1], [t for t in best[2] if isinstance(t, dict)]) if best else (None, None)

    def pump(self, timeout_s: float) -> None:
        """Handle what arrives for up to ``timeout_s`` seconds (0: everything already queued, without
        waiting); resubmit what needs it."""
        deadline = time.monotonic() + timeout_s
        for _ in range(PUMP_MAX):  # a flood cannot keep the caller here for ever
            remaining = deadline - time.monotonic()
            try:
                item = self.t.inbox.get(timeout=remaining) if remaining > 0 else self.t.inbox.get_nowait()
            except queue.Empty:
                break
            self._handle(item)
        now = self.elapsed()
        for track in self.tracks.values():
            every = self.refresh_s if track.accepted else self.resubmit_s
            if not track.final and now - track.last_submit >= every:
                self._send_submit(track)

    def _handle(self, item: Incoming) -> None:
        try:
            msg = decode(item.payload or b"")
        except RemoteInputError as exc:
            self.malformed += 1
            log.warning("dropped malformed message on %s: %s", item.key, exc)
            return
        now = self.elapsed()
        if msg.kind == "snapshot":
            self.snapshot = msg
        elif msg.kind == "world_event":
            if msg.detail.get("again") and any(  # the world repeats its captures to robots that start late
                    (e.name, e.subject, e.t) == (msg.name, msg.subject, msg.t) for e in self.world_events):
                return
            self.world_events.append(msg)
        elif msg.kind in ("accepted", "rejected"):
            track = self.tracks.get(msg.task_id)
            if track is None:
                if msg.kind == "rejected":
                    self.refusals[msg.task_id] = msg.reason
                return
            if msg.kind == "accepted":
                track.accepted = True
                track.times.setdefault("accepted", now)
            else:
                track.rejected = msg.reason
        elif msg.kind == "elected":
            if msg.term > self.term:
                first = self.term == 0
                self.leader, self.term = msg.sender, msg.term
                if not first:
                    self._leader_changed()
        elif msg.kind == "status":
            self.statuses.append((now, msg))
            if msg.team == "society" and msg.term > self.term:
                first = self.term == 0
                self.leader, self.term = msg.sender, msg.term
                if not first:
                    self._leader_changed()
            if msg.team == "society" and msg.term < self.term:
                return  # a deposed leader's view (frozen, resumed): the current leader's is the one
            track = self.tracks.get(msg.task_id)
            if track is None and msg.team == "society" and msg.task_kind:
                # a task the robots raised themselves (an evader found): follow it too
                track = self.discovered.setdefault(msg.task_id, TaskTrack(
                    Task(id=msg.task_id, kind=msg.task_kind), accepted=True))
            if track is None or track.final:
                return
            track.accepted = True
            track.state, track.robot, track.price, track.reason = msg.state, msg.robot, msg.price, msg.reason
            track.times.setdefault(msg.state, now)

    def _leader_changed(self) -> None:
        # a new leader does not know what the old one held: offer it everything unfinished again
        for track in self.tracks.values():
            if not track.final and track.accepted:
                track.accepted = False

    @property
    def all_final(self) -> bool:
        return all(t.final for t in self.tracks.values()) and all(t.final for t in self.discovered.values())

    def captured(self) -> set[str]:
        return {e.subject for e in self.world_events if e.name == "capture"}

    # --- queries ------------------------------------------------------------------------
    def org_nodes(self, timeout_s: float = 2.0) -> list[OrgNode]:
        nodes = []
        for key, data in self.t.get(self.keys.org_all, timeout_s=timeout_s):
            try:
                nodes.append(OrgNode.model_validate_json(data))
            except ValueError as exc:
                log.warning("bad org node from %s: %s", key, exc)
        return nodes

    def stats(self, timeout_s: float = 2.0) -> dict[str, dict]:
        out = {}
        for key, data in self.t.get(self.keys.stats_all, timeout_s=timeout_s):
            try:
                out[Keys.last_segment(key)] = json.loads(data)
            except ValueError:
                log.warning("bad stats from %s", key)
        return out


def open_client(net: NetConfig, keys: Keys, client_id: str) -> tuple[Transport, SocietyClient]:
    t = Transport(net)
    try:
        return t, SocietyClient(t, keys, client_id)
    except Exception:
        t.close()
        raise
