"""Shrinking a failing nemesis to a smallest one that still fails (delta debugging, in the manner of
QuickCheck's shrinking and Zeller's ddmin: chunks of a long nemesis first, then single lines).

:func:`shrink` is pure over a failure predicate ``fails(nemesis) -> bool``; :func:`sim_predicate`
makes one from a failing simulated seed: the same seed (network and target picks), the same
scenario, and a failure that shares a sign with the original one (an invariant it violated, or
that it did not finish), so the shrink does not wander to another bug.

Steps, each kept only while the nemesis still fails:

1. a periodic line is unrolled into its starts before the run's end (one line each), if the
   unrolled nemesis still fails, so each start can be dropped alone;
2. a nemesis of more than ``CHUNKED`` lines (an unrolled one can have hundreds) first loses chunks:
   half its lines, then quarters, and so on (ddmin's complements); then one line at a time, again
   and again, until no single line can go;
3. halve each duration (down to 0.2 s, whole ms), then try each fault without its duration where
   a fault may have none (a kill that never comes back is not tried: it is a harder fault).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from .nemesis import FaultSpec, Nemesis, plan

Fails = Callable[[Nemesis], bool]
MIN_DURATION_S = 0.2
CHUNKED = 8  #: a nemesis of more lines than this first loses chunks of lines (ddmin), then single ones


@dataclass
class Shrunk:
    nemesis: Nemesis
    runs: int  #: how many times the predicate was asked
    steps: list[str] = field(default_factory=list)  #: what each kept change was
    exhausted: bool = False  #: the run budget ended the shrink before it was done


class _Budget(Exception):
    pass


def _with(nem: Nemesis, faults: list[FaultSpec]) -> Nemesis:
    return nem.model_copy(update={"fault": tuple(faults)})


def unroll(nem: Nemesis, until_s: float) -> Nemesis:
    """``nem`` with each periodic line replaced by its starts before ``until_s`` (s), one line each.

    The starts keep their order (the driver picks targets in time order, then in line order)."""
    lines: list[tuple[int, int, FaultSpec]] = []
    for p in plan(nem, until_s):
        spec = p.spec
        if spec.every_s is not None:
            spec = FaultSpec(**(spec.model_dump(exclude={"every_s", "from_s", "until_s"}) | {"at_s": p.t}))
        lines.append((p.t_ms, p.seq, spec))
    return _with(nem, [s for _, _, s in sorted(lines, key=lambda x: (x[0], x[1]))])


def shrink(nem: Nemesis, fails: Fails, max_runs: int = 80, until_s: float | None = None) -> Shrunk:
    """A smallest nemesis that still ``fails``, from ``nem`` (which must fail: it is not asked again).

    ``until_s``: unroll periodic lines up to this time (s) first (None: keep them as they are).
    ``max_runs``: the predicate is asked at most this often (the best found so far is returned).
    """
    out = Shrunk(nem, 0)

    def ask(candidate: Nemesis, why: str) -> bool:
        if out.runs >= max_runs:
            raise _Budget
        out.runs += 1
        if fails(candidate):
            out.nemesis = candidate
            out.steps.append(why)
            return True
        return False

    try:
        if until_s is not None and any(f.every_s is not None for f in nem.fault):
            ask(unroll(nem, until_s), "unrolled the periodic lines")
        size = len(out.nemesis.fault) // 2 if len(out.nemesis.fault) > CHUNKED else 0
        while size > 1:  # a long nemesis (an unrolled one) first loses chunks, halving their size
            i = 0
            while i < len(out.nemesis.fault) and len(out.nemesis.fault) > size:
                faults = list(out.nemesis.fault)
                if not ask(_with(out.nemesis, faults[:i] + faults[i + size:]),
                           f"dropped {size} lines from line {i}"):
                    i += size
            size //= 2
        changed = True
        while changed and len(out.nemesis.fault) > 1:
            changed = False
            i = 0
            while i < len(out.nemesis.fault) and len(out.nemesis.fault) > 1:
                faults = list(out.nemesis.fault)
                dropped = faults.pop(i)
                if ask(_with(out.nemesis, faults), f"dropped {dropped.action} of {dropped.target} at "
                                                   f"{dropped.at_s if dropped.at_s is not None else dropped.from_s} s"):
                    changed = True
                else:
                    i += 1
        for i in range(len(out.nemesis.fault)):
            while (d := out.nemesis.fault[i].duration_s) is not None and d > MIN_DURATION_S:
                shorter = max(MIN_DURATION_S, round(d / 2, 3))
                faults = list(out.nemesis.fault)
                faults[i] = faults[i].model_copy(update={"duration_s": shorter})
                if not ask(_with(out.nemesis, faults), f"line {i}: duration {d} -> {shorter} s"):
                    break
    except _Budget:
        out.exhausted = True
    return out


def signature(run: dict) -> set[str]:
    """What a failed simulated run shows: the invariants it violated, and ``unfinished``."""
    sig = {k for k, n in run["violations"].items() if n}
    if not run["finished"]:
        sig.add("unfinished")
    if run.get("error"):
        sig.add("error")
    return sig


#: a shrink judges "unfinished" at this fraction of the run's horizon: a run that has not finished by
#: then (600 s simulated for the sweep, 20 times its fault-free length) is taken not to, and each
#: candidate that keeps failing costs a quarter of the wall time (the shrunk file is checked at the
#: full horizon once, :func:`verified`)
UNFINISHED_HORIZON = 0.25


def sim_predicate(sc, seed: int, want: set[str], limits=None, wall_s: float = 120.0) -> Fails:
    """``fails(nemesis)`` for scenario ``sc`` simulated with ``seed``: a run whose :func:`signature`
    shares something with ``want`` (the original failure's); "unfinished" is judged at
    ``UNFINISHED_HORIZON`` of the horizon."""
    from .check import Limits
    from .sim import run_sim

    short = sc.model_copy(update={"timeout_s": sc.timeout_s * UNFINISHED_HORIZON}) if "unfinished" in want else sc

    def fails(nem: Nemesis) -> bool:
        try:
            run = run_sim(short, nem, seed, limits or Limits(), wall_s)
        except Exception:  # noqa: BLE001 - a core that raises fails too
            return "error" in want
        return bool(signature(run) & want) and not run["ok"]
    return fails


def verified(sc, nem: Nemesis, want: set[str], limits=None, wall_s: float = 600.0) -> bool:
    """Does ``nem`` fail as ``want`` says on the scenario's full horizon (its own seed)?"""
    from .check import Limits
    from .sim import run_sim

    run = run_sim(sc, nem, nem.seed, limits or Limits(), wall_s)
    return bool(signature(run) & want) and not run["ok"]
