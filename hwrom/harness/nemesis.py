"""Nemesis schedules: which faults, when, for how long, aimed at which role (TOML, validated by pydantic).

A schedule is pure data; :class:`Plan` turns it into timed actions and :func:`pick` aims one at
robots from a view of the live organisation, both with a seeded RNG and no clock, so the same
seed and the same organisation give the same faults (the real-process and the simulated runs
share this module).

Example (times in seconds from the tasks' submission)::

    name = "sweep-leaders"
    [[fault]]
    action = "kill"          # kill | pause | restart | actuator | sensor | battery | radio | partition | forge
    target = "team_leader"   # random | member | holder | team_leader | society_leader | minority | majority | robot
    level = 2                # team_leader: the level of the team whose leader is hit
    at_s = 4.0               # once, at this time ...
    [[fault]]
    action = "pause"
    target = "member"
    every_s = 10.0           # ... or one every k seconds, from from_s until until_s
    from_s = 2.0
    duration_s = 3.0         # then resumed (a world fault is turned off; a kill restarted)
"""

from __future__ import annotations

import random
from importlib import resources
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from hwrom.cli import tomlfile
from schemas.world import radio_group

Action = Literal["kill", "pause", "restart", "actuator", "sensor", "battery", "radio", "partition", "forge"]
#: ``member``: a robot that leads no team; ``holder``: a member that holds a task (it has work to lose)
Role = Literal["random", "member", "holder", "team_leader", "society_leader", "minority", "majority", "robot"]
#: what ending a fault of each action means (none: it ends by itself, or never)
END_OF = {"pause": "resume", "kill": "restart", "actuator": "actuator", "sensor": "sensor", "battery": "battery",
          "radio": "radio", "partition": "partition", "forge": "forge"}

#: the nemesis files that ship beside the built-in scenarios
BUILTIN = Path(str(resources.files("hwrom.cli") / "scenarios" / "nemesis"))
NEMESIS_GROUP = "hwrom.nemeses"  #: entry-point group of the nemesis files installed packages bring


class NemesisError(ValueError):
    """The nemesis file cannot be used; the message is one line and names the field."""


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class FaultSpec(_Strict):
    """One line of the schedule: a fault, its timing, its duration and its target role."""

    action: Action
    target: Role = "random"
    level: int | None = Field(default=None, ge=1, le=16)  #: team_leader: the team's level
    robot: str | None = None  #: target "robot": this id
    at_s: float | None = Field(default=None, ge=0.0, allow_inf_nan=False)
    every_s: float | None = Field(default=None, gt=0.0, allow_inf_nan=False)
    from_s: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    until_s: float | None = Field(default=None, gt=0.0, allow_inf_nan=False)
    duration_s: float | None = Field(default=None, gt=0.0, allow_inf_nan=False)
    value: float | None = Field(default=None, allow_inf_nan=False)  #: battery level / sensor noise (m) / partition: radio group
    #: forge: who sends the hostile traffic (``insider``: with the target robot's real key; ``outsider``: none)
    mode: Literal["insider", "outsider"] | None = None
    rate_hz: float | None = Field(default=None, gt=0.0, le=1000.0, allow_inf_nan=False)  #: forge: messages a second

    @model_validator(mode="after")
    def _consistent(self) -> "FaultSpec":
        if (self.at_s is None) == (self.every_s is None):
            raise ValueError("give exactly one of at_s (once) or every_s (a rate)")
        if self.target == "team_leader" and self.level is None:
            raise ValueError("target team_leader needs level (the team's level, 1 = the society's teams)")
        if self.target != "team_leader" and self.level is not None:
            raise ValueError("level is only for target team_leader")
        if (self.target == "robot") != (self.robot is not None):
            raise ValueError("robot (an id) goes with target robot, and only with it")
        if self.action == "pause" and self.duration_s is None:
            raise ValueError("a pause needs duration_s (a freeze that never ends is a kill)")
        if self.action == "restart" and self.duration_s is not None:
            raise ValueError("a restart has no duration_s (a kill with duration_s is restarted after it)")
        if self.action == "battery" and self.value is not None and not 0.0 <= self.value <= 1.0:
            raise ValueError("a battery value is a level 0..1")
        if self.action == "partition" and radio_group(self.value) is None:
            raise ValueError("a partition's value is the radio group its targets go to, a whole number 1..1000")
        if (self.action == "forge") != (self.mode is not None) or (self.action != "forge" and self.rate_hz is not None):
            raise ValueError("mode (insider or outsider) and rate_hz go with action forge, and only with it")
        if self.action == "forge" and (self.duration_s is None or self.rate_hz is None):
            raise ValueError("a forge needs rate_hz (messages a second) and duration_s (how long it sends)")
        if self.until_s is not None and self.until_s <= self.from_s:
            raise ValueError("until_s must be after from_s")
        return self


class Nemesis(_Strict):
    name: str = "nemesis"
    description: str = ""
    seed: int = 0  #: default seed of the target picks (``--seed`` overrides it)
    fault: tuple[FaultSpec, ...] = Field(min_length=1)


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN.glob("*.toml"))


def installed() -> dict[str, tuple[Path, str]]:
    """Nemesis files installed packages announce (``hwrom.nemeses``): name -> (file, where from)."""
    return tomlfile.announced(NEMESIS_GROUP)


def resolve(ref: str | Path) -> Path:
    """A path to a nemesis file, or the name of a built-in or installed one.

    Raises:
        NemesisError: none of these, naming the built-in and installed ones.
    """
    return tomlfile.resolve_named(ref, BUILTIN, NEMESIS_GROUP, "nemesis", NemesisError)


def load(ref: str | Path) -> Nemesis:
    """Read and validate a nemesis file (or a built-in one by name).

    Raises:
        NemesisError: missing file, bad TOML, or a field that does not validate (named).
    """
    path = resolve(ref)
    return tomlfile.validate(path, tomlfile.read(path, NemesisError), Nemesis, NemesisError)


def do_action(spec: FaultSpec) -> str:
    """The action a driver hands to ``do``: a forge carries its mode (``forge:insider``), its rate as the value."""
    return f"forge:{spec.mode}" if spec.action == "forge" else spec.action


# --- timing -------------------------------------------------------------------------------------------

def ms(seconds: float) -> int:
    """Seconds as whole milliseconds: every due time is compared in these, never in floats."""
    return round(seconds * 1000)


@dataclass(order=True)
class Planned:
    """One timed action: a fault starting (``end`` False) or ending, due ``t_ms`` (ms from the schedule's start)."""

    t_ms: int
    seq: int
    spec: FaultSpec = field(compare=False)
    index: int = field(compare=False)  #: which line of the schedule
    end: bool = field(default=False, compare=False)
    targets: tuple[str, ...] = field(default=(), compare=False)  #: an end: whom the start hit

    @property
    def t(self) -> float:
        """The due time in s (for reports; compare ``t_ms``)."""
        return self.t_ms / 1000


def plan(nemesis: Nemesis, horizon_s: float) -> list[Planned]:
    """Every fault start due before ``horizon_s`` (s), in time order (ends are added as starts fire).

    Times are whole milliseconds (:func:`ms`), so a rate's k-th time is exact and a due time compares
    equal to the clock that reached it.
    """
    out = []
    seq = 0
    horizon = ms(horizon_s)
    for i, spec in enumerate(nemesis.fault):
        if spec.at_s is not None:
            times = [ms(spec.at_s)] if ms(spec.at_s) < horizon else []
        else:
            assert spec.every_s is not None
            start, step = ms(spec.from_s), max(1, ms(spec.every_s))
            until = min(ms(spec.until_s) if spec.until_s is not None else horizon, horizon)
            times = list(range(start, until, step))
        for t in times:
            out.append(Planned(t, seq, spec, i))
            seq += 1
    return sorted(out)


# --- aiming ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class OrgView:
    """What the nemesis needs of the live organisation."""

    alive: tuple[str, ...]
    society_leader: str | None = None
    team_leaders: dict[int, tuple[str, ...]] = field(default_factory=dict)  #: level -> leaders of teams there
    holders: tuple[str, ...] = ()  #: robots that hold a leaf of the organisation (a task done alone)

    @property
    def leaders(self) -> set[str]:
        return {r for rs in self.team_leaders.values() for r in rs} | ({self.society_leader} - {None})


def org_view(tree, alive: list[str]) -> OrgView:
    """An :class:`OrgView` from an assembled :class:`schemas.OrgNode` tree (or None) and the live robots."""
    teams: dict[int, set[str]] = {}
    holders: set[str] = set()

    def walk(n) -> None:
        if n.level >= 1 and n.children and n.leader:
            teams.setdefault(n.level, set()).add(n.leader)
        elif n.level >= 1 and n.leader:
            holders.add(n.leader)
        for c in n.children:
            walk(c)
    if tree is not None:
        walk(tree)
    return OrgView(tuple(sorted(alive)), tree.leader if tree is not None else None,
                   {k: tuple(sorted(v)) for k, v in teams.items()}, tuple(sorted(holders)))


def pick(spec: FaultSpec, view: OrgView, rng: random.Random, exclude: set[str] = frozenset()) -> tuple[str, ...]:
    """The robots ``spec`` aims at, given the organisation; () when its role is vacant.

    ``exclude``: robots already down under another fault (not aimed at again).
    """
    alive = [r for r in view.alive if r not in exclude]
    if spec.target == "robot":
        return (spec.robot,) if spec.robot in alive or spec.robot in view.alive else ()
    if not alive:
        return ()
    if spec.target == "random":
        return (rng.choice(alive),)
    if spec.target == "society_leader":
        return (view.society_leader,) if view.society_leader in alive else ()
    if spec.target == "team_leader":
        cands = [r for r in view.team_leaders.get(spec.level or 0, ()) if r in alive]
        return (rng.choice(cands),) if cands else ()
    if spec.target in ("member", "holder"):
        cands = [r for r in alive if r not in view.leaders and (spec.target == "member" or r in view.holders)]
        return (rng.choice(cands),) if cands else ()
    n = len(view.alive)
    size = max(1, (n - 1) // 2) if spec.target == "minority" else n // 2 + 1
    return tuple(sorted(rng.sample(alive, min(size, len(alive)))))
