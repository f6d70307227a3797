"""Goals T, relations C, norms R, income EU and the recursive organisation node ROS."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from ._base import FiniteFloat, Frozen, NonNegFloat, PosFloat, RobotId, TaskId


class Task(Frozen):
    """A goal of the organisation: a task submitted from outside or a subtask.

    ``params`` is kind-specific and validated by the task kind's own model when
    the task is accepted; ``reward`` is the income (EU) offered for it.
    """

    id: TaskId
    kind: str = Field(pattern=r"^[a-z][a-z0-9_]{0,31}$")
    params: dict[str, Any] = Field(default_factory=dict)
    reward: NonNegFloat = 1.0
    deadline_s: PosFloat | None = None  #: seconds after acceptance; None: no deadline
    parent: TaskId | None = None  #: the task this one was decomposed from
    level: int = Field(default=0, ge=0, le=64)  #: depth in the organisation


class Relation(Frozen):
    """A cooperation or constraint relation between two goals of one level (the paper's C)."""

    kind: Literal["priority", "parallel", "sequence", "resource"]
    a: TaskId
    b: TaskId  #: for sequence/priority: ``a`` comes before ``b``
    resource: str | None = None


class Norms(Frozen):
    """Behaviour norms R: structure, forming, bidding and selection rules, as data.

    Norms combine by taking the stricter of each rule (the paper's intersection
    of the behaviours allowed at each level): see :meth:`combine`.
    """

    #: structure rule: two parallel goals never go to the same robot
    parallel_distinct_robots: bool = True
    #: forming rule: prefer fewer members when decomposing
    prefer_fewer_members: bool = True
    #: bidding rule: a robot holding a task may bid for another
    bid_while_busy: bool = False
    #: selection rule
    selection: Literal["least_reward"] = "least_reward"
    #: call for proposals closes at this deadline if not every bidder answered
    cfp_timeout_s: PosFloat = 0.5
    #: an award not confirmed within this time goes to the next best bid
    award_timeout_s: PosFloat = 0.5
    #: a manager that heard nothing from a goal's holder for this long asks again (re-sends the award)
    supervise_s: PosFloat = 2.0
    #: bid rounds tried for a goal before it is reported failed
    max_rounds: int = Field(default=4, ge=1, le=100)
    #: income multiplier applied when a round finds no taker
    reward_raise: FiniteFloat = Field(default=1.25, ge=1.0, le=10.0)
    #: a team whose goal waits this long for a free robot gives its task back to the level above (its
    #: members are released): teams that hold each other's robots never wait for each other for ever
    staff_wait_s: PosFloat = 10.0

    def combine(self, other: "Norms") -> "Norms":
        """The norms in force where both apply: each rule at its stricter setting."""
        return Norms(
            parallel_distinct_robots=self.parallel_distinct_robots or other.parallel_distinct_robots,
            prefer_fewer_members=self.prefer_fewer_members or other.prefer_fewer_members,
            bid_while_busy=self.bid_while_busy and other.bid_while_busy,
            selection="least_reward",
            cfp_timeout_s=min(self.cfp_timeout_s, other.cfp_timeout_s),
            award_timeout_s=min(self.award_timeout_s, other.award_timeout_s),
            supervise_s=min(self.supervise_s, other.supervise_s),
            max_rounds=min(self.max_rounds, other.max_rounds),
            reward_raise=min(self.reward_raise, other.reward_raise),
            staff_wait_s=min(self.staff_wait_s, other.staff_wait_s),
        )


class OrgNode(Frozen):
    """ROS_k^(i,j) = <id_ros, id_robot, ROS^(i+1,l), T, C, R, EU>, recursive.

    A node with no children at a level above 0 is an individual robot.
    """

    id_ros: str
    leader: RobotId | None = None  #: id_robot: the robot bearing this sub-organisation
    level: int = Field(ge=0)
    position: int = Field(default=0, ge=0)
    children: tuple["OrgNode", ...] = ()
    goals: tuple[TaskId, ...] = ()
    relations: tuple[Relation, ...] = ()
    norms: Norms = Norms()
    income: NonNegFloat = 0.0  #: EU: what the organisation paid for this node's goals
    paid: NonNegFloat = 0.0  #: EU this node's leader paid out to its members
    term: int = Field(default=0, ge=0)

    @model_validator(mode="after")
    def _children_one_level_down(self) -> "OrgNode":
        for child in self.children:
            if child.level != self.level + 1:
                raise ValueError(f"child {child.id_ros} at level {child.level} under level {self.level}")
        return self

    def depth(self) -> int:
        """Number of levels in this subtree (a single node has 1)."""
        return 1 + max((c.depth() for c in self.children), default=0)
