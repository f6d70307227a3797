"""One cooperative robot's protocol core: society, contractor and manager roles together.

Sans-IO: every entry point takes ``now`` (seconds on the driver's monotonic
clock) and returns nothing; the driver collects effects with :meth:`drain` and
re-arms one timer from :meth:`next_timer`. No I/O, no clock reads, no threads.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

from schemas import (
    Claim,
    CooperativeRobot,
    Norms,
    OrgNode,
    ProtocolMessage,
    Sighting,
    Task,
    TaskAccepted,
    TaskRejected,
    TaskSubmit,
)

from ..kinds import Plan, kind_of
from .contractor import Contractor, Held
from .effects import Effect
from .manager import FINAL, GoalState, Manager
from .port import Port
from .society import ElectionTimes, Role, Society

_CONTRACTOR_KINDS = {"cfp", "award", "cancel", "reject"}  # "claim", "sighting": the node
_MANAGER_KINDS = {"propose", "refuse", "confirm", "decline", "done", "failure", "withdraw"}
_DEDUP_WINDOW = 4096
MAX_REPLANS = 1  #: a failed team re-decomposes its task this many times before it reports failure up
#: finished teams a robot keeps (in its organisation view, and their managers for late messages);
#: older ones are forgotten, so a long-lived society's robots do not grow without bound
KEEP_FINISHED_TEAMS = 16


@dataclass(frozen=True)
class Discovery:
    """How a robot raises tasks for what it finds itself (evaders)."""

    pursuers: int = 3  #: ring size of a capture: the world's capture count
    ring_m: float = 1.0  #: m, inside the world's capture radius
    claim_window_s: float = 0.2  #: a lower id's claim within this window wins
    share_every_s: float = 0.5  #: a robot that sees a claimed target shares where, this often
    capture_reward: float = 10.0
    capture_deadline_s: float | None = None
    #: the arena's walls (x0, y0, x1, y1) m from the known map, if any: a capture ring counts them
    bounds: tuple[float, float, float, float] | None = None


@dataclass
class Team:
    """A team this robot leads: the task it decomposed and the plan."""

    held: Held
    plan: Plan
    reported: bool = False
    attempt: int = 0  #: re-decompositions so far


class RobotCore:
    """The protocol engine of one robot.

    Args:
        profile: the robot's CR frame.
        norms: the society's global norms.
        times: election timing.
    """

    def __init__(self, profile: CooperativeRobot, norms: Norms = Norms(), times: ElectionTimes = ElectionTimes(),
                 discovery: Discovery | None = None) -> None:
        self.profile = profile
        self.me = profile.id
        self.norms = norms
        self.port = Port(self.me)
        self.society = Society(self.port, profile, times)
        self.society.on_change = self._leader_changed
        self.contractor = Contractor(self.port, profile, start=self._start_task, stop=self._stop_team)
        self.managers: dict[str, Manager] = {}
        self.teams: dict[str, Team] = {}  #: teams this robot leads, by team id (= the decomposed task's id)
        self._finished_teams: OrderedDict[str, None] = OrderedDict()  #: reported teams, oldest first
        #: those not yet reported up, checked after every input (a dict: ordered, so runs repeat)
        self._open_teams: dict[str, None] = {}
        self.alive: set[str] = {self.me}
        self._seen: OrderedDict[tuple[str, str], None] = OrderedDict()
        self.discovery = discovery or Discovery()
        self.sightings: dict[str, tuple[float, float, float, float, float]] = {}  #: target -> x, y, vx, vy, t
        self.claims: dict[str, str] = {}  #: target -> the robot that organises it
        self.captured: set[str] = set()
        self._claiming: dict[str, tuple[Task, float]] = {}  #: our claims still in their window
        self._shared_at: dict[str, float] = {}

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
        self.contractor.manager_lost(robot, now)
        for target, who in list(self.claims.items()):
            # the finder is gone, or our own claim lost its manager: the next sighting claims again
            if who == robot or (who == self.me and target not in self._claiming and not self._works_on(target)):
                del self.claims[target]
        for m in list(self.managers.values()):
            m.member_down(robot, now)
        self._pump(now)

    def update_body(self, pose: tuple[float, float], battery: float, actuator_ok: bool, now: float) -> None:
        self.contractor.update_body(pose, battery, actuator_ok, now)
        self._pump(now)

    def execution_finished(self, task_id: str, ok: bool, now: float, reason: str = "", result: dict | None = None) -> None:
        self.contractor.finished(task_id, ok, reason, result or {}, now)
        self._pump(now)

    def handle_timer(self, now: float) -> None:
        self._claims_due(now)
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
        times += [until for _, until in self._claiming.values()]
        times += [m.next_timer() for m in self.managers.values()]
        return min((t for t in times if t is not None), default=None)

    # --- routing ----------------------------------------------------------------------
    def _pump(self, now: float) -> None:
        """Handle the messages we sent to ourselves (the leader bids on its own calls), then
        close the teams whose goals are all final."""
        while True:
            while self.port.local:
                msg = self.port.local.pop(0)
                self._dispatch(msg, now)
            if not self._close_teams(now):
                break

    # --- discovered tasks: the first finder organises --------------------------------------
    def target_seen(self, target: str, kind: str, x: float, y: float, vx: float, vy: float, now: float) -> None:
        """Our own sensing saw ``target``: share it with the team, and claim it if nobody has."""
        self.sightings[target] = (x, y, vx, vy, now)
        if kind != "evader" or target in self.captured:
            return
        if target in self.claims and now - self._shared_at.get(target, -1e9) >= self.discovery.share_every_s:
            self._shared_at[target] = now
            self.port.send(Sighting(msg_id=self.port.new_id(), sender=self.me, term=self.society.leader_term,
                                    target=target, x=x, y=y, vx=vx, vy=vy))
        if target in self.claims or target in self._claiming:
            return
        d = self.discovery
        task = Task(id=f"capture-{target}", kind="capture", reward=d.capture_reward, deadline_s=d.capture_deadline_s,
                    params={"target": target, "x": round(x, 3), "y": round(y, 3), "pursuers": d.pursuers,
                            "ring_m": d.ring_m, **({"bounds": list(d.bounds)} if d.bounds is not None else {})})
        self._claiming[target] = (task, now + d.claim_window_s)
        self.claims[target] = self.me
        self.port.send(self._claim_msg(task, False))
        self.port.record("claim", self.society.leader_term, target=target, task=task.id)
        self._pump(now)

    def world_event(self, name: str, subject: str, now: float) -> None:
        if name == "capture":
            self.captured.add(subject)
            self._claiming.pop(subject, None)

    def _works_on(self, target: str) -> bool:
        return any(h.task.params.get("target") == target for h in self.contractor.held)

    def _organising(self, target: str) -> bool:
        return self.claims.get(target) == self.me and target not in self._claiming

    def _claim_msg(self, task: Task, organising: bool) -> Claim:
        return Claim(msg_id=self.port.new_id(), sender=self.me, term=self.society.leader_term, task=task,
                     organising=organising)

    def _on_claim(self, msg: Claim, now: float) -> None:
        target = str(msg.task.params.get("target", ""))
        if not target or target in self.captured:
            return
        if msg.sender == self.me:  # our own broadcast, delivered locally
            if self.is_leader and msg.organising:
                self.managers[Society.TEAM].adopt(msg.task, self.me, now)
            return
        holder = self.claims.get(target)
        if self._organising(target) and not (msg.organising and msg.sender < self.me):
            # the first finder keeps it: tell the late claimer who organises
            mine = next((h.task for h in self.contractor.held if h.task.id == msg.task.id), msg.task)
            self.port.send(self._claim_msg(mine, True), "inbox", msg.sender)
            return
        if holder is None or msg.organising or msg.sender < holder:
            self.claims[target] = msg.sender
            if holder == self.me:  # someone else organises it: yield
                self._claiming.pop(target, None)
                for i, h in enumerate(self.contractor.held):
                    if h.task.id == msg.task.id:
                        self.contractor.release(i, f"organised by {msg.sender}", now)
                        break
                self.port.record("claim_yielded", self.society.leader_term, target=target, to=msg.sender)
        if self.is_leader and msg.organising and self.claims[target] == msg.sender:
            self.managers[Society.TEAM].adopt(msg.task, msg.sender, now)

    def _claims_due(self, now: float) -> None:
        for target, (task, until) in list(self._claiming.items()):
            if now < until:
                continue
            del self._claiming[target]
            if self.claims.get(target) != self.me or target in self.captured:
                continue
            manager = self.society.leader if self.society.leader is not None else self.me
            held = Held(task, manager, Society.TEAM, self.society.leader_term, f"claim:{task.id}", 0.0, self.norms)
            self.port.record("organising", held.term, task=task.id, target=target)
            self.contractor.adopt(held, now)
            self.port.send(self._claim_msg(task, True))  # the leader (maybe us) adopts it from this

    # --- formation (the paper's steps 3, 4, 8 and 9) -------------------------------------
    def _start_task(self, held: Held, now: float) -> bool:
        """A confirmed task: do it alone, or decompose it and lead a team (True)."""
        kind = kind_of(held.task)
        plan = kind.plan(held.task, self.profile)
        if plan is None:
            return False
        team_id = held.task.id
        norms = held.norms.combine(plan.norms) if plan.norms is not None else held.norms
        m = Manager(self.port, team_id, 1, norms, plan.relations)
        m.members = set(self.alive)
        self.managers[team_id] = m
        self.teams[team_id] = Team(held, plan)
        self._open_teams[team_id] = None
        self.port.record("team_formed", 1, team=team_id, level=held.task.level + 1,
                         goals=[t.id for t in plan.subtasks], parent=held.manager)
        for sub in plan.subtasks:
            m.add_goal(sub, now, announce=False)
        m.handle_timer(now)  # one call for every goal of the new team
        return True

    def _stop_team(self, held: Held, reason: str, now: float) -> None:
        """The team's task ended early: release every member."""
        team = self.teams.pop(held.task.id, None)
        self._open_teams.pop(held.task.id, None)
        m = self.managers.pop(held.task.id, None)
        if team is None or m is None:
            return
        m.cancel_all(reason, now)
        self.port.record("team_dissolved", m.term, team=held.task.id, reason=reason)

    def _close_teams(self, now: float) -> bool:
        """Report each finished team to the level above; True if anything changed.

        A team whose goals failed (after the manager's own rounds with raised income)
        first re-decomposes the task, ``MAX_REPLANS`` times at most (step 9); then it
        reports the failure up, and the level above adjusts in turn.
        """
        changed = False
        for team_id in list(self._open_teams):
            team = self.teams[team_id]
            m = self.managers.get(team_id)
            goals = [m.goals[t.id] for t in team.plan.subtasks if t.id in m.goals] if m is not None else []
            if m is None or team.reported or not goals or not all(g.state in FINAL for g in goals):
                continue
            failed = {g.task.id: g.reason for g in goals if g.state is GoalState.FAILED}
            changed = True
            if failed and team.attempt < MAX_REPLANS:
                plan = kind_of(team.held.task).plan(team.held.task, self.profile, team.attempt + 1)
                if plan is not None and not {t.id for t in plan.subtasks} & set(m.goals):
                    team.attempt += 1
                    team.plan = plan
                    m.relations = plan.relations
                    self.port.record("replanned", m.term, team=team_id, attempt=team.attempt,
                                     goals=[t.id for t in plan.subtasks], failed=sorted(failed))
                    for sub in plan.subtasks:
                        m.add_goal(sub, now, announce=False)
                    m.handle_timer(now)
                    continue
            team.reported = True
            self._open_teams.pop(team_id, None)
            self._forget_old_teams(team_id)
            if failed:
                self.port.record("team_failed", m.term, team=team_id, failed=failed)
                why = "; ".join(f"{k}: {v}" for k, v in sorted(failed.items()))
                self.contractor.finished(team_id, False, f"subtasks failed ({why})", {}, now)
            else:
                self.port.record("team_done", m.term, team=team_id, income=sum(m.income.values()))
                self.contractor.finished(team_id, True, "", {"subtasks": len(goals)}, now)
        return changed

    def _forget_old_teams(self, finished: str) -> None:
        """Keep the ``KEEP_FINISHED_TEAMS`` most recently finished teams; drop the rest entirely."""
        self._finished_teams[finished] = None
        while len(self._finished_teams) > KEEP_FINISHED_TEAMS:
            old, _ = self._finished_teams.popitem(last=False)
            if old in self._open_teams:  # re-opened since (a resubmitted task): still live
                continue
            self.teams.pop(old, None)
            self.managers.pop(old, None)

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
        elif kind == "claim":
            self._on_claim(msg, now)
        elif kind == "sighting":
            prev = self.sightings.get(msg.target)
            if prev is None or prev[4] < now:
                self.sightings[msg.target] = (msg.x, msg.y, msg.vx, msg.vy, now)
        # accepted / rejected / status are for clients and observers

    def _leader_changed(self, old: str | None, new: str | None, now: float) -> None:
        team = Society.TEAM
        if new is not None:
            # what we organise as finders now answers to the new leader, which adopts it from our claim
            for h in self.contractor.held:
                if h.auction_id.startswith("claim:"):
                    h.manager, h.term = new, self.society.leader_term
                    self.port.send(self._claim_msg(h.task, True), "inbox", new)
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
    def income(self) -> dict:
        """EU accounting: what this robot earned (the prices it was paid) and what each team
        it manages paid out to its members."""
        return {"income": round(self.contractor.income, 6),
                "paid": {team: round(sum(m.income.values()), 6) for team, m in self.managers.items() if m.income}}

    def _children(self, m: Manager, level: int) -> tuple[OrgNode, ...]:
        """Placeholder nodes for the holders of a manager's goals; each holder reports its own fully."""
        nodes = []
        for i, (gid, g) in enumerate(m.goals.items()):
            if g.holder is None:
                continue
            nodes.append(OrgNode(id_ros=f"ros-{gid}", leader=g.holder, level=level, position=i, goals=(gid,), term=m.term,
                                 income=m.income.get(g.holder, 0.0) if g.state is GoalState.DONE else 0.0))
        return tuple(nodes)

    def org_nodes(self) -> list[OrgNode]:
        """This robot's own nodes in the organisation (ROS): the society node if it leads the
        society, and one node per task it holds (with its team's members if it decomposed it)."""
        out = []
        society_mgr = self.managers.get(Society.TEAM)
        if society_mgr is not None and self.is_leader:
            out.append(OrgNode(
                id_ros="society", leader=self.me, level=0, children=self._children(society_mgr, 1),
                goals=tuple(society_mgr.goals), norms=self.norms, term=self.society.leader_term,
                income=sum(g.task.reward for g in society_mgr.goals.values() if g.state is GoalState.DONE)))
        for h in self.contractor.held + [t.held for t in self.teams.values() if t.held not in self.contractor.held]:
            level = h.task.level + 1
            team = self.teams.get(h.task.id) if h.leading or h.task.id in self.teams else None
            m = self.managers.get(h.task.id) if team is not None else None
            out.append(OrgNode(
                id_ros=f"ros-{h.task.id}", leader=self.me, level=level,
                children=self._children(m, level + 1) if m is not None else (),
                goals=tuple(m.goals) if m is not None else (h.task.id,),
                relations=m.relations if m is not None else (), norms=m.norms if m is not None else h.norms,
                income=h.price, term=m.term if m is not None else h.term))
        if not out:
            out.append(OrgNode(id_ros=f"robot-{self.me}", leader=self.me, level=1, norms=self.norms,
                               income=self.contractor.income, term=self.society.leader_term))
        return out
