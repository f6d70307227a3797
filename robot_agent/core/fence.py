"""Authority fenced down the chain: when a team's leader may give work anew, and when a holder's authority
is superseded (pure functions over the held task; no I/O, no clock).

A team leader's authority is its parent's award. A leader elected as a lost leader's successor holds the
team's task by a hand-over the parent has not answered yet (``Held.awaiting_parent``): the parent gives the
task anew to another robot once ``HANDOVER_S`` passed with no hand-over (``manager.HANDOVER_S``), and from
then on two instances of the team would give the same parts out. So a successor gives work anew only
within ``HANDOVER_S`` of its election, or once the parent's award (its receipt) came back; what its members
hold goes on either way. A leader that suspects its parent gives nothing anew until the parent is back
(``Held.parent_silent``).

A call of a team, in a newer term of it than the award of something we hold there, offers that task again:
the team was formed anew under a newer authority (our leader was replaced, or the parent gave the team's
task to another) and our copy is superseded, whoever the caller is (``supersedes``), unless it is the parent
our hand-over goes to.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .manager import HANDOVER_S

if TYPE_CHECKING:
    from .contractor import Held


def may_give(held: Held, elected_at: float | None, now: float) -> bool:
    """May the team we lead for ``held`` give work anew at ``now`` (s, core clock)? ``elected_at``: when we
    took the team over as a successor (None: we formed it on an award)."""
    if held.parent_silent:
        return False
    return not (held.awaiting_parent and elected_at is not None and now >= elected_at + HANDOVER_S)


def supersedes(held: Held, team: str, term: int, parent: bool = False) -> bool:
    """Does a call of ``team`` in ``term`` that offers ``held``'s task again supersede our copy of it? Yes
    while we wait for a lost manager's successor (this is it, calling anew), or from a newer term of the
    team; never from the parent our hand-over goes to (``parent``: the caller is the manager we hand over to,
    or the society's elected leader for a task of the society's team): it takes the task out of its call once
    our hand-over arrives (letting the task go would make the hand-over's receipt look like a new award, and
    the call's winner would lead the same team in the same term)."""
    if held.team != team or (held.awaiting_parent and parent):
        return False
    return held.orphaned_at is not None or term > held.term

