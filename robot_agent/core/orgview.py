"""The organisation as one robot sees it (ROS nodes it bears) and its income accounting (EU).

EU means one thing everywhere: a node's ``income`` is what the organisation
paid for its goals (the price its parent awarded, or the society's rewards for
what it finished), and ``paid`` is what it paid out to its members.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from schemas import OrgNode

from .manager import GoalState, Manager
from .society import Society

if TYPE_CHECKING:
    from .node import RobotCore


def income(core: "RobotCore") -> dict:
    """What this robot earned (the prices it was paid) and what each team it manages paid out."""
    return {"income": round(core.contractor.income, 6),
            "paid": {team: round(sum(m.income.values()), 6) for team, m in core.managers.items() if m.income}}


def _children(m: Manager, level: int) -> tuple[OrgNode, ...]:
    """Placeholder nodes for the holders of a manager's goals; each holder reports its own fully."""
    nodes = []
    for i, (gid, g) in enumerate(m.goals.items()):
        if g.holder is None:
            continue
        nodes.append(OrgNode(id_ros=f"ros-{gid}", leader=g.holder, level=level, position=i, goals=(gid,), term=m.term,
                             income=(g.price or 0.0) if g.state is GoalState.DONE else 0.0))
    return tuple(nodes)


def org_nodes(core: "RobotCore") -> list[OrgNode]:
    """This robot's own nodes in the organisation (ROS): the society node if it leads the society,
    and one node per task it holds (with its team's members if it decomposed it)."""
    out = []
    society_mgr = core.managers.get(Society.TEAM)
    if society_mgr is not None and core.is_leader:
        out.append(OrgNode(
            id_ros="society", leader=core.me, level=0, children=_children(society_mgr, 1),
            goals=tuple(society_mgr.goals), norms=core.norms, term=core.society.leader_term,
            income=sum(g.task.reward for g in society_mgr.goals.values() if g.state is GoalState.DONE),
            paid=sum(society_mgr.income.values())))
    teams = core.formation.teams
    for h in core.contractor.held + [t.held for t in teams.values() if t.held not in core.contractor.held]:
        level = h.task.level + 1
        team = teams.get(h.task.id) if h.leading or h.task.id in teams else None
        m = core.managers.get(h.task.id) if team is not None else None
        out.append(OrgNode(
            id_ros=f"ros-{h.task.id}", leader=core.me, level=level,
            children=_children(m, level + 1) if m is not None else (),
            goals=tuple(m.goals) if m is not None else (h.task.id,),
            relations=m.relations if m is not None else (), norms=m.norms if m is not None else h.norms,
            income=h.price, paid=sum(m.income.values()) if m is not None else 0.0,
            term=m.term if m is not None else h.term))
    if not out:
        out.append(OrgNode(id_ros=f"robot-{core.me}", leader=core.me, level=1, norms=core.norms,
                           income=core.contractor.income, term=core.society.leader_term))
    return out
