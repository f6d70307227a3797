"""Firing a nemesis plan as time passes: pure (the caller gives the time, the organisation and the hands).

The same driver runs real processes (:mod:`hwrom.harness.chaos`) and the simulated network
(:mod:`hwrom.harness.sim`); only ``view`` (the live organisation) and ``do`` (inject one action at
one robot) differ.
"""

from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import dataclass, field
from typing import Callable

from .nemesis import END_OF, Nemesis, OrgView, Planned, do_action, ms, pick, plan

#: ``do(action, robot, active, value)``: inject; raises to say it could not (the driver logs why)
Do = Callable[[str, str, bool, "float | None"], None]


@dataclass
class Driver:
    """Fires every planned fault whose time has come; schedules each fault's end after its duration.

    Times are whole milliseconds from the start of the schedule (the tasks' submission): the caller
    brings its clock to a due time and passes that time, so no due time is ever compared in floats
    (a clock that subtracts its start time lands a hair before 3.1 s and never reached it). ``log``
    keeps one entry per start, end or skip, for the run's report (its ``t_s`` in s).
    """

    nemesis: Nemesis
    seed: int
    horizon_s: float
    log: list[dict] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._picks: dict[str, int] = {}  #: how many starts of one key have picked (two equal lines differ)
        self._queue: list[Planned] = plan(self.nemesis, self.horizon_s)
        heapq.heapify(self._queue)
        self._seq = itertools.count(len(self._queue))
        self.down: set[str] = set()  #: robots under a kill or pause, not aimed at again until it ends

    def next_due_ms(self) -> int | None:
        """When the next start or end is due (ms from the schedule's start), None when nothing is left."""
        return self._queue[0].t_ms if self._queue else None

    def pending_ends(self) -> int:
        return sum(p.end for p in self._queue)

    def step(self, t_ms: int, view: Callable[[], OrgView], do: Do) -> list[dict]:
        """Fire everything due at or before ``t_ms`` (ms); returns the log entries added."""
        added = []
        snapshot: OrgView | None = None
        while self._queue and self._queue[0].t_ms <= t_ms:
            p = heapq.heappop(self._queue)
            if p.end:
                added += self._end(p, do)
                continue
            if snapshot is None:
                snapshot = view()
            targets = pick(p.spec, snapshot, self._rng(p), self.down)
            entry = {"t_s": p.t, "fault": p.index, "action": p.spec.action, "role": p.spec.target,
                     "level": p.spec.level, "targets": list(targets)}
            if not targets:
                entry["skipped"] = f"no {p.spec.target} to aim at"
                added.append(entry)
                continue
            done = []
            for robot in targets:
                try:
                    do(do_action(p.spec), robot, True, p.spec.rate_hz if p.spec.action == "forge" else p.spec.value)
                    done.append(robot)
                except Exception as exc:  # noqa: BLE001 - a fault that cannot be injected is logged, never fatal
                    entry.setdefault("errors", []).append(f"{robot}: {exc}")
            entry["targets"] = done
            added.append(entry)
            if p.spec.action in ("kill", "pause"):
                self.down |= set(done)
            if p.spec.duration_s is not None and done and p.spec.action in END_OF:
                end_ms = p.t_ms + max(1, ms(p.spec.duration_s))  # an end strictly after its start
                heapq.heappush(self._queue, Planned(end_ms, next(self._seq), p.spec, p.index,
                                                    end=True, targets=tuple(done)))
            snapshot = None  # the organisation changes under a fault
        self.log += added
        return added

    def _rng(self, p: Planned) -> random.Random:
        """The seeded RNG of one start's pick, keyed by the seed, its time and what it aims at, not by
        the picks before it: dropping another line (a shrink) leaves this one's pick as it was, given
        the same organisation."""
        s = p.spec
        key = f"{self.seed}/{p.t_ms}/{s.action}/{s.target}/{s.level}/{s.robot}"
        n = self._picks[key] = self._picks.get(key, -1) + 1
        return random.Random(f"{key}/{n}")

    def _end(self, p: Planned, do: Do) -> list[dict]:
        action = "start" if p.spec.action == "kill" else END_OF[p.spec.action]  # a killed robot comes back
        action = do_action(p.spec) if action == "forge" else action
        entry = {"t_s": p.t, "fault": p.index, "action": action, "end_of": p.spec.action,
                 "targets": list(p.targets)}
        for robot in p.targets:
            try:
                do(action, robot, False, None)
            except Exception as exc:  # noqa: BLE001
                entry.setdefault("errors", []).append(f"{robot}: {exc}")
            self.down.discard(robot)
        return [entry]

    def end_all(self, do: Do) -> list[dict]:
        """End every fault still running (a run ending: resume the frozen, repair the broken)."""
        added = []
        for p in sorted(x for x in self._queue if x.end):
            if p.spec.action != "kill":  # a dead robot stays dead at the end
                added += self._end(p, do)
        self._queue = [x for x in self._queue if not x.end]
        heapq.heapify(self._queue)
        self.log += added
        return added
