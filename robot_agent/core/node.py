"""One cooperative robot's protocol core: society, contractor and manager roles together.

Sans-IO: every entry point takes ``now`` (seconds on the driver's monotonic
clock) and returns nothing; the driver collects effects with :meth:`drain` and
re-arms one timer from :meth:`next_timer`. No I/O, no clock reads, no threads.
"""

from __future__ import annotations

from collections import OrderedDict

from schemas import (
    CooperativeRobot,
    Norms,
    OrgNode,
    ProtocolMessage,
    TaskAccepted,
    TaskRejected,
    TaskSubmit,
)

from ..kinds import kind_of
from .contractor import Contractor
from .effects import Effect
from .manager import FINAL, Manager
from .port import Port
from .society import ElectionTimes, Role, Society

_CONTRACTOR_KINDS = {"cfp", "award", "cancel", "reject"}
_MANAGER_KINDS = {"propose", "refuse", "confirm", "decline", "done", "failure", "withdraw"}
_DEDUP_WINDOW = 4096


class RobotCore:
    """The protocol engine of one robot.

    Args:
        profile: the robot's CR frame.
        norms: the society's global norms.
        times: election timing.
    """

    def __init__(self, profile: CooperativeRobot, norms: Norms = Norms(), times: ElectionTimes = ElectionTimes()) -> None:
        self.profile = profile
        self.me = profile.id
        self.norms = norms
        self.port = Port(self.me)
        self.society = Society(self.port, profile, times)
        self.society.on_change = self._leader_changed
        self.contractor = Contractor(self.port, profile)
        self.managers: dict[str, Manager] = {}
        self.alive: set[str] = {self.me}
        self._seen: OrderedDict[tuple[str, str], None] = OrderedDict()

    @property
    def stats(self):
        return self.port.stats

    @property
    def is_leader(self) -> bool:
        return self.society.role is Role.LEADER

    # --- inputs ----------------------------------------------------------------------
    def start(self, now: float) -> None:
        self.society.start(now)
        self._pump(now)

    def receive(self, msg: ProtocolMessage, now: float) -> None:
        """A decoded protocol message from the network."""
        if msg.sender == self.me:
            return  # our own broadcast, already handled locally
        key = (msg.sender, msg.msg_id)
        if key in self._seen:
            self.port.drop("duplicate", msg)
            return
        self._seen[key] = None
        if len(self._seen) > _DEDUP_WINDOW:
            self._seen.popitem(last=False)
        self.port.stats[f"recv.{msg.kind}"] += 1
        self._dispatch(msg, now)
        self._pump(now)

    def member_up(self, robot: str, now: float) -> None:
        if robot in self.alive:
            return
        self.alive.add(robot)
        self.port.record("member_up", self.society.term, robot=robot)
        self.society.member_up(robot, now)
        for m in self.managers.values():
            m.member_up(robot, now)
        self._pump(now)

    def member_down(self, robot: str, now: float) -> None:
        if robot not in self.alive or robot == self.me:
            return
        self.alive.discard(robot)
        self.port.record("member_down", self.society.term, robot=robot)
        self.society.member_down(robot, now)
        for m in self.managers.values():
            m.member_down(robot, now)
        self._pump(now)

    def update_body(self, pose: tuple[float, float], battery: float, actuator_ok: bool, now: float) -> None:
        self.contractor.update_body(pose, battery, actuator_ok, now)
        self._pump(now)

    def execution_finished(self, task_id: str, ok: bool, now: float, reason: str = "", result: dict | None = None) -> None:
        self.contractor.finished(task_id, ok, reason, result or {}, now)
        self._pump(now)

    def handle_timer(self, now: float) -> None:
        self.society.handle_timer(now)
        self.contractor.handle_timer(now)
        for m in list(self.managers.values()):
            m.handle_timer(now)
        self._pump(now)

    # --- outputs ----------------------------------------------------------------------
    def drain(self) -> list[Effect]:
        return self.port.drain()

    def next_timer(self) -> float | None:
        times = [self.society.next_timer(), self.contractor.next_timer()]
        times += [m.next_timer() for m in self.managers.values()]
        return min((t for t in times if t is not None), default=None)

    # --- routing ----------------------------------------------------------------------
    def _pump(self, now: float) -> None:
        """Handle the messages we sent to ourselves (the leader bids on its own calls)."""
        while self.port.local:
            msg = self.port.local.pop(0)
            self._dispatch(msg, now)

    def _dispatch(self, msg: ProtocolMessage, now: float) -> None:
        kind = msg.kind
        if kind in _CONTRACTOR_KINDS:
            getattr(self.contractor, f"on_{kind}")(msg, now)
        elif kind in _MANAGER_KINDS:
            if getattr(msg, "to", self.me) != self.me:
                return
            m = self.managers.get(msg.team)
            if m is None:
                self.port.drop("no_manager", msg)
                return
            m.on_message(msg, now)
        elif kind == "hello":
            self.society.on_hello(msg, now)
        elif kind == "candidacy":
            self.society.on_candidacy(msg, now)
        elif kind == "elected":
            self.society.on_elected(msg, now)
        elif kind == "vote":
            if msg.to == self.me:
                self.society.on_vote(msg, now)
        elif kind == "submit":
            self._on_submit(msg, now)
        # accepted / rejected / status are for clients and observers

    def _leader_changed(self, old: str | None, new: str | None, now: float) -> None:
        team = Society.TEAM
        if new == self.me:
            m = self.managers.get(team)
            if m is None:
                m = self.managers[team] = Manager(self.port, team, self.society.leader_term, self.norms)
            else:
                m.term = self.society.leader_term  # still leading, in a newer term
            m.members = set(self.alive)
            m.handle_timer(now)
        elif team in self.managers:
            # no longer the leader: the new leader's clients resubmit what is unfinished
            self.port.record("manager_stopped", self.society.term, team=team,
                             unfinished=[g for g, s in self.managers[team].goals.items() if s.state not in FINAL])
            del self.managers[team]

    def _on_submit(self, msg: TaskSubmit, now: float) -> None:
        if not self.is_leader:
            self.port.stats["submit.not_leader"] += 1
            return
        m = self.managers[Society.TEAM]
        head = dict(msg_id=self.port.new_id(), sender=self.me, term=self.society.leader_term, team=Society.TEAM,
                    to=msg.sender)
        try:
            kind_of(msg.task).params(msg.task)
        except (KeyError, ValueError) as exc:
            self.port.send(TaskRejected(**head, task_id=msg.task.id, reason=str(exc)), "inbox", msg.sender)
            return
        if not m.add_goal(msg.task, now):
            m.resend_status(msg.task.id)
        self.port.send(TaskAccepted(**head, task_id=msg.task.id), "inbox", msg.sender)

    # --- views --------------------------------------------------------------------------
    def org_node(self) -> OrgNode:
        """This robot's own node in the organisation (ROS)."""
        society_mgr = self.managers.get(Society.TEAM)
        if society_mgr is not None:
            holders: dict[str, list[str]] = {}
            for gid, g in society_mgr.goals.items():
                if g.holder is not None:
                    holders.setdefault(g.holder, []).append(gid)
            children = tuple(
                OrgNode(id_ros=f"robot-{r}", leader=r, level=1, position=i, goals=tuple(gs),
                        income=society_mgr.income.get(r, 0.0), term=self.society.leader_term)
                for i, (r, gs) in enumerate(sorted(holders.items()))
            )
            return OrgNode(id_ros="society", leader=self.me, level=0, children=children,
                           goals=tuple(society_mgr.goals), norms=self.norms,
                           income=sum(g.task.reward for g in society_mgr.goals.values() if g.state.value == "done"),
                           term=self.society.leader_term)
        return OrgNode(id_ros=f"robot-{self.me}", leader=self.me, level=1,
                       goals=tuple(h.task.id for h in self.contractor.held), norms=self.norms,
                       income=self.contractor.income, term=self.society.leader_term)
