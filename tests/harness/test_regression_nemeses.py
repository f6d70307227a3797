"""The shrunk failing nemeses of tests/harness/nemeses/ that the core no longer fails: each replays in the
simulator (deterministic per seed) clean, every task done. A file here failed on the core before its fix
(docs/harness.md, section 7, says which fix and what it was)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hwrom.cli.scenario import load
from hwrom.harness.nemesis import load as load_nemesis
from hwrom.harness.sim import run_sim

NEMESES = Path(__file__).parent / "nemeses"

#: file -> what it witnessed before its fix
FIXED = {
    # a call of a newer team term from the holder's own manager (its team formed anew) superseded nothing
    "sweep-random-13": "single_holder",
    "transport-random-15": "single_holder",
    # a robot started again followed a resumed leader of an older term than one its peers had followed
    "sweep-random-14": "terms_monotonic",
    "pursuit-random-14": "terms_monotonic, single_holder",
    # a successor whose parent never answered its hand-over went on giving work beside the parent's new team
    "sweep-hostile-11": "single_holder",
    # voters with older replicated state voted by rank alone (themselves first): no society leader for ever
    "transport-random-72": "no_task_lost, unfinished",
    # a hand-over naming as its predecessor the robot the call had just awarded (a new life) took the goal back
    "sweep-random-4": "one_leader_per_term",
    # clean since earlier fixes (the roster), kept as regressions
    "transport-random-17": "one_leader_per_term",
    "sweep-hostile-20": "no_task_lost",
    "visit-random-66": "unfinished",
    "pursuit-random-28": "single_holder",
}


@pytest.mark.parametrize("name", sorted(FIXED))
def test_a_fixed_nemesis_replays_clean_and_every_task_is_done(name):
    nem = load_nemesis(NEMESES / f"{name}.toml")
    run = run_sim(load(name.split("-")[0]), nem, nem.seed)
    assert run["finished"], f"{name}: unfinished ({run.get('guard')})"
    assert not any(run["violations"].values()), f"{name} ({FIXED[name]} before): " + "; ".join(
        v["message"] for v in run.get("violation_details", []))
