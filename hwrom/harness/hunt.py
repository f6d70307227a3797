"""Many simulated seeds under a nemesis (given, or drawn per seed), the drawn distribution, and the
failing seeds shrunk to nemesis files: what ``hwrom chaos --sim`` runs.

Files go to ``out_dir``: ``seed-N.toml`` for each drawn nemesis (``--nemesis random``), and
``seed-N-shrunk.toml`` for each shrunk failure; each replays with ``hwrom chaos -s S --sim
--nemesis FILE`` (the file's ``seed`` is the run's).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from schemas.scenario import Scenario

from .check import Limits
from .generate import Space, distribution, draw, probe, seed_figures, write
from .nemesis import Nemesis, plan
from .shrink import shrink, signature, sim_predicate, verified
from .sim import WALL_S, run_seeds


def drawer(sc: Scenario, space: Space | None = None) -> tuple[Space, Callable[[int], Nemesis]]:
    """The scenario's :class:`Space` (probed unless given) and ``seed -> nemesis``."""
    space = space or probe(sc)
    return space, lambda seed: draw(seed, space)


def hunt(sc: Scenario, nemesis: Nemesis | None, seeds: range, limits: Limits = Limits(), wall_s: float = WALL_S,
         out_dir: Path | None = None, shrink_seeds: int = 1, shrink_runs: int = 80,
         progress: Callable[[str], None] = lambda s: None) -> dict:
    """Run ``seeds`` of ``sc`` under ``nemesis`` (None: one drawn per seed); the :func:`run_seeds`
    summary, plus ``distribution`` (drawn nemeses), ``nemesis_files`` and ``shrunk``.

    ``shrink_seeds``: shrink this many failing seeds (the first ones), ``shrink_runs`` runs each at most.
    """
    space, gen = drawer(sc) if nemesis is None else (None, None)
    nem_of = gen if gen is not None else (lambda seed: nemesis)
    summary = run_seeds(sc, gen if gen is not None else nemesis, seeds, limits, wall_s=wall_s, keep_runs=True)
    runs = summary.pop("runs_detail")
    if gen is not None:
        summary["space"] = {"span_s": space.span_s, "levels": list(space.levels)}
        figures = [seed_figures(gen(r["seed"]), r) for r in runs]
        summary["distribution"] = distribution(figures)
        summary["per_seed"] = [{k: f[k] for k in ("seed", "n_drawn", "n_fired", "leader", "overlap", "partition")}
                               for f in figures]
        if out_dir is not None:
            for r in runs:
                write(gen(r["seed"]), out_dir / f"seed-{r['seed']}.toml",
                      f"hwrom chaos -s {sc.name} --sim --nemesis THIS_FILE replays seed {r['seed']} exactly")
            summary["nemesis_files"] = str(out_dir)
    summary["shrunk"] = {}
    for r in [r for r in runs if not r["ok"]][:shrink_seeds]:
        seed, want = r["seed"], signature(r)
        progress(f"shrinking seed {seed} ({', '.join(sorted(want))})")
        start = nem_of(seed).model_copy(update={"seed": seed})
        result = shrink(start, sim_predicate(sc, seed, want, limits, wall_s), max_runs=shrink_runs,
                        until_s=r["sim_s"])
        entry = {"signature": sorted(want), "lines_before": len(start.fault),
                 "starts_before": len(plan(start, r["sim_s"])), "lines": len(result.nemesis.fault),
                 "runs": result.runs, "exhausted": result.exhausted, "steps": result.steps,
                 "verified": "unfinished" not in want or verified(sc, result.nemesis, want, limits, wall_s)}
        if out_dir is not None:
            shrunk = result.nemesis.model_copy(update={"name": f"{start.name}-shrunk",
                                                       "description": f"{sc.name} seed {seed} shrunk: "
                                                                      f"{', '.join(sorted(want))}"})
            path = write(shrunk, out_dir / f"seed-{seed}-shrunk.toml",
                         f"{sc.name}, seed {seed}: fails with {', '.join(sorted(want))}\n"
                         f"hwrom chaos -s {sc.name} --sim --nemesis THIS_FILE")
            entry["file"] = str(path)
        summary["shrunk"][seed] = entry
    return summary
