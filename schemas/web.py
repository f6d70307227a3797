"""The horizontal web: the paper's cooperation relation C between sibling team leaders, on the wire.

Sibling team leaders (the leaders of the goals one manager gave out) talk peer to peer, never
through their parent: each broadcasts its load (``web_load``); a leader behind asks a sibling
that offers idle robots for some (``web_borrow``); the lender agrees (``web_lend``), and from
then on neither offers them again within the policy's minimum stay. ``WebPolicy`` is the
frozen switch and its norms (docs/protocol.md, *The horizontal web*).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from ._base import Frozen, NonNegFloat, PosFloat, RobotId, TaskId
from .messages import _Protocol

#: robots one load message offers, or one borrow asks for, at most
MAX_WEB_ROBOTS = 64


class WebPolicy(Frozen):
    """The horizontal web's switch and norms (a scenario's ``[web]``; off unless ``enabled``)."""

    enabled: bool = False
    #: s, a leader's load is broadcast at most this often (and again this often while it offers robots)
    period_s: PosFloat = 1.0
    #: s, a robot lent is not offered again by its lender, nor by its borrower, within this
    min_stay_s: NonNegFloat = 20.0
    #: s of work: a team borrows only for a waiting part with at least this much work ahead of it in its sequence
    cost_threshold_s: NonNegFloat = 10.0
    #: s, a team borrows at most once within this (no thrash: its last borrow must have had time to staff)
    cooldown_s: NonNegFloat = 5.0


class WebLoad(_Protocol):
    """Broadcast by a team leader: its load, for its siblings (``group``: the team that gave its task).

    ``team``/``term``: the sender's own team and its term there."""

    kind: Literal["web_load"] = "web_load"
    group: str = Field(min_length=1, max_length=128)
    waiting: int = Field(ge=0, le=256)  #: its parts that wait for robots (serialised behind others)
    remaining_s: NonNegFloat = 0.0  #: s of work in its waiting parts, by their routes
    idle: tuple[RobotId, ...] = Field(default=(), max_length=MAX_WEB_ROBOTS)  #: idle members it offers


class WebBorrow(_Protocol):
    """A leader behind asks the sibling that offered them for ``robots`` (``team``: the borrower's team)."""

    kind: Literal["web_borrow"] = "web_borrow"
    to: RobotId
    lender: TaskId  #: the lender's team
    robots: tuple[RobotId, ...] = Field(min_length=1, max_length=MAX_WEB_ROBOTS)


class WebLend(_Protocol):
    """The lender's answer: ``robots`` have left its roster for the borrower's (``team``: the borrower's
    team); empty if none is idle any more."""

    kind: Literal["web_lend"] = "web_lend"
    to: RobotId
    lender: TaskId
    robots: tuple[RobotId, ...] = Field(default=(), max_length=MAX_WEB_ROBOTS)
