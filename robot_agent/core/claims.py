"""Discovered tasks: the first finder organises (the paper's pursuit example), and sightings are shared.

A robot that senses a target some task kind wants done (an evader becomes a
capture) claims it on the broadcast key; within the claim window a lower id's
claim wins; the winner holds the task itself, organises its team and tells
the society leader, which adopts the goal without a call. Robots that see a
claimed target share where it is, so its team can follow it out of sight.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable

from schemas import Claim, CooperativeRobot, Norms, Sighting, Task

from ..kinds.base import Discovery
from .contractor import Contractor, Held
from .outbox import Outbox
from .plugins import KindGuard, KindRefused
from .society import Society

MAX_SIGHTINGS = 256  #: targets whose last known place a robot keeps (oldest forgotten first)


class Claims:
    """Claims and sightings of one robot.

    Args:
        adopt: called with (task, organiser, now) when the society leader should adopt a
            claimed goal (the node checks that this robot leads).
        goal_open: whether the society has a task id as a goal not yet finished, as this robot knows.
            A target whose goal it has is never claimed again: its team elects a successor, or the
            society leader gives it anew, and a second claim would race them.
    """

    def __init__(self, port: Outbox, profile: CooperativeRobot, norms: Norms, society: Society,
                 contractor: Contractor, kinds: KindGuard, discovery: Discovery,
                 adopt: Callable[[Task, str, float], None], goal_open: Callable[[str], bool]) -> None:
        self.port = port
        self.me = profile.id
        self.profile = profile
        self.norms = norms
        self.society = society
        self.contractor = contractor
        self.kinds = kinds
        self.discovery = discovery
        self._adopt = adopt
        self._goal_open = goal_open
        #: target -> x, y, vx, vy (m, m/s) and when (the driver's clock) it was seen there
        self.sightings: OrderedDict[str, tuple[float, float, float, float, float]] = OrderedDict()
        self.claims: dict[str, str] = {}  #: target -> the robot that organises it
        self.tasks: dict[str, str] = {}  #: target -> the id of the task claimed for it
        self.captured: set[str] = set()
        self._claiming: dict[str, tuple[Task, float]] = {}  #: our claims still in their window
        self._shared_at: dict[str, float] = {}

    # --- helpers -------------------------------------------------------------------------
    def _remember(self, target: str, where: tuple[float, float, float, float, float]) -> None:
        self.sightings[target] = where
        self.sightings.move_to_end(target)
        while len(self.sightings) > MAX_SIGHTINGS:
            self.sightings.popitem(last=False)

    def works_on(self, target: str) -> bool:
        return any(self.kinds.target(h.task) == target for h in self.contractor.held)

    def _organising(self, target: str, task_id: str) -> bool:
        """We organise ``target``: our claim won its window, or we hold its goal (a team's successor)."""
        return (self.claims.get(target) == self.me and target not in self._claiming) or any(
            h.task.id == task_id for h in self.contractor.held)

    def _claim_msg(self, task: Task, organising: bool) -> Claim:
        return Claim(msg_id=self.port.new_id(), sender=self.me, term=self.society.leader_term, task=task,
                     organising=organising)

    def next_timer(self) -> float | None:
        return min((until for _, until in self._claiming.values()), default=None)

    # --- our own sensing ---------------------------------------------------------------
    def target_seen(self, target: str, kind: str, x: float, y: float, vx: float, vy: float, now: float) -> None:
        """Our sensing saw ``target``: share it with the team, and claim it if nobody has."""
        self._remember(target, (x, y, vx, vy, now))
        if target in self.captured:
            return
        if target in self.claims and now - self._shared_at.get(target, -1e9) >= self.discovery.share_every_s:
            self._shared_at[target] = now
            self.port.send(Sighting(msg_id=self.port.new_id(), sender=self.me, term=self.society.leader_term,
                                    target=target, x=x, y=y, vx=vx, vy=vy))
        if target in self.claims or target in self._claiming:
            return
        task = self.kinds.discovered(target, kind, x, y, self.discovery, self.profile)
        if task is None or self._goal_open(task.id):
            return
        self._claiming[target] = (task, now + self.discovery.claim_window_s)
        self.claims[target], self.tasks[target] = self.me, task.id
        self.port.send(self._claim_msg(task, False))
        self.port.record("claim", self.society.leader_term, target=target, task=task.id)

    def world_event(self, name: str, subject: str) -> None:
        if name == "capture":
            self.captured.add(subject)
            self._claiming.pop(subject, None)

    # --- messages -------------------------------------------------------------------------
    def on_sighting(self, msg: Sighting, now: float) -> None:
        """A team-mate's sighting: kept only for a target someone claimed or we work on."""
        if msg.sender not in self.society.members:
            self.port.refuse("not_member", msg)
            return
        if msg.target not in self.claims and not self.works_on(msg.target):
            self.port.drop("unclaimed_target", msg)
            return
        prev = self.sightings.get(msg.target)
        if prev is None or prev[4] < now:
            self._remember(msg.target, (msg.x, msg.y, msg.vx, msg.vy, now))

    def on_claim(self, msg: Claim, now: float) -> None:
        if msg.sender != self.me and msg.sender not in self.society.members:
            self.port.refuse("not_member", msg)
            return
        try:
            self.kinds.check(msg.task, self.profile)
        except KindRefused:
            self.port.refuse("bad_task", msg)
            return
        target = self.kinds.target(msg.task)
        if not target or target in self.captured:
            return
        if msg.sender == self.me:  # our own broadcast, delivered locally
            if msg.organising:
                self._adopt(msg.task, self.me, now)
            return
        holder = self.claims.get(target)
        if self._organising(target, msg.task.id) and not (msg.organising and msg.sender < self.me):
            # the first finder keeps it: tell the late claimer who organises
            mine = next((h.task for h in self.contractor.held if h.task.id == msg.task.id), msg.task)
            self.port.send(self._claim_msg(mine, True), "inbox", msg.sender)
            return
        if holder is None or msg.organising or msg.sender < holder:
            self.claims[target], self.tasks[target] = msg.sender, msg.task.id
            if holder == self.me:  # someone else organises it: yield
                self._claiming.pop(target, None)
                for i, h in enumerate(self.contractor.held):
                    if h.task.id == msg.task.id:
                        self.contractor.release(i, f"organised by {msg.sender}", now)
                        break
                self.port.record("claim_yielded", self.society.leader_term, target=target, to=msg.sender)
        if msg.organising and self.claims[target] == msg.sender:
            self._adopt(msg.task, msg.sender, now)

    # --- time and membership ----------------------------------------------------------------
    def due(self, now: float) -> None:
        """Claims whose window passed: the ones still ours are organised by us."""
        for target, (task, until) in list(self._claiming.items()):
            if now < until:
                continue
            del self._claiming[target]
            if self.claims.get(target) != self.me or target in self.captured:
                continue
            manager = self.society.leader if self.society.leader is not None else self.me
            # the society pays the finder the task's reward: it was never auctioned
            held = Held(task, manager, Society.TEAM, self.society.leader_term, f"claim:{task.id}", task.reward,
                        self.norms)
            self.port.record("organising", held.term, task=task.id, target=target)
            self.contractor.adopt(held, now)
            self.port.send(self._claim_msg(task, True))  # the leader (maybe us) adopts it from this

    def member_down(self, robot: str) -> None:
        for target, who in list(self.claims.items()):
            # the finder is gone, or our own claim lost its manager: the next sighting claims again, unless
            # the society has the goal (the organiser's team elects a successor, or the leader gives it anew)
            if (who == robot or (who == self.me and target not in self._claiming and not self.works_on(target))) \
                    and not self._goal_open(self.tasks.get(target, "")):
                del self.claims[target]
                self.tasks.pop(target, None)

    def leader_changed(self, new: str) -> None:
        """What we organise as finders now answers to the new leader, which adopts it from our claim."""
        for h in self.contractor.held:
            if h.auction_id.startswith("claim:"):
                h.manager, h.term, h.orphaned_at = new, self.society.leader_term, None
                self.port.send(self._claim_msg(h.task, True), "inbox", new)
