"""Generated nemeses: deterministic per seed, replayed exactly from their file, and as hard as issue 21
asks (the minimums counted on what fired, from the runs' histories)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hwrom.cli.scenario import load
from hwrom.harness.generate import (
    KINDS,
    LEADERS,
    MAX_DURATION_S,
    MIN_DURATION_S,
    TAKES_OUT,
    Space,
    distribution,
    draw,
    fired,
    overlapping,
    probe,
    seed_figures,
    write,
)
from hwrom.harness.hunt import hunt
from hwrom.harness.nemesis import load as load_nemesis, plan
from hwrom.harness.sim import run_sim

SWEEP = Space(span_s=23.0, levels=(1, 2), start_s=0.25)


def test_a_seed_draws_the_same_nemesis_every_time_and_seeds_differ():
    assert draw(7, SWEEP) == draw(7, SWEEP)
    assert len({draw(s, SWEEP).model_dump_json() for s in range(50)}) == 50
    assert draw(7, SWEEP).seed == 7


def test_a_drawn_nemesis_written_as_toml_loads_back_equal(tmp_path: Path):
    for s in range(60):
        nem = draw(s, SWEEP)
        assert load_nemesis(write(nem, tmp_path / f"seed-{s}.toml", "a comment\non two lines")) == nem


def _drawn_intervals(nem) -> list[dict]:
    return [{"t_s": p.t, "end_s": p.t + p.spec.duration_s if p.spec.duration_s else None} for p in plan(nem, 1e6)]


def test_two_hundred_seeds_draw_what_issue_21_asks_for():
    nems = [draw(s, SWEEP) for s in range(1, 201)]
    starts = [plan(n, 1e6) for n in nems]
    assert all(3 <= len(st) <= 10 for st in starts)
    assert all(any(p.spec.target in LEADERS and p.spec.action in TAKES_OUT for p in st) for st in starts)
    assert sum(any(p.spec.action == "partition" for p in st) for st in starts) >= 200 / 3
    inside = sum(any(q.spec.action != "partition" and p.t <= q.t <= p.t + p.spec.duration_s
                     for p in st if p.spec.action == "partition" for q in st) for st in starts)
    assert inside >= 200 / 3  # faults during a partition
    assert sum(overlapping(_drawn_intervals(n), 60.0) for n in nems) > 150
    durations = [f.duration_s for n in nems for f in n.fault if f.duration_s is not None]
    assert min(durations) >= MIN_DURATION_S and max(durations) <= MAX_DURATION_S
    assert min(durations) < 0.3 and max(durations) > 9.0
    times = [p.t_ms for st in starts for p in st]
    assert not any(t % 500 == 0 for t in times)  # no round times
    kinds = {p.spec.action for st in starts for p in st}
    assert kinds == set(KINDS) | {"partition"}
    roles = {(p.spec.target, p.spec.level) for st in starts for p in st}
    assert {("society_leader", None), ("team_leader", 1), ("team_leader", 2), ("holder", None), ("member", None),
            ("random", None), ("minority", None), ("majority", None)} <= roles


def test_a_scenario_without_teams_aims_no_fault_at_a_team_leader():
    flat = Space(span_s=8.0, levels=())
    assert not any(f.target == "team_leader" for s in range(100) for f in draw(s, flat).fault)


def test_the_probe_finds_the_levels_and_the_span_of_a_scenario():
    space = probe(load("transport"))
    assert space.levels == (1,) and 3.0 <= space.span_s <= 10.0 and 0.0 < space.start_s < 1.0


def test_replaying_the_written_file_gives_the_identical_history(tmp_path: Path):
    sc = load("transport")
    space = probe(sc)
    for seed in (3, 4):
        nem = draw(seed, space)
        a = run_sim(sc, nem, seed, keep_history=True)
        replayed = load_nemesis(write(nem, tmp_path / f"seed-{seed}.toml"))
        b = run_sim(sc, replayed, replayed.seed, keep_history=True)
        assert a["history"] == b["history"] and a["fired"] == b["fired"] and len(a["fired"]) > 3


def test_what_fired_is_read_from_the_history_with_the_role_the_target_held():
    sc = load("transport")
    run = run_sim(sc, draw(5, probe(sc)), 5)
    got = fired(run)
    starts = [e for e in run["fired"] if "end_of" not in e and e["targets"]]
    assert [(f["t_s"], f["action"]) for f in got] == [(e["t_s"], e["action"]) for e in starts]
    leaders = [f for f in got if f["role"] == "society_leader"]
    assert leaders and all(f["held"] for f in leaders)
    assert all(f["end_s"] is None or f["end_s"] >= f["t_s"] for f in got)


# whole simulated runs, about 80 s each on a quiet machine: the suite's 120 s limit (a guard against a
# hang, not a judgement of speed) tripped beside the real-process tests on a loaded one
@pytest.mark.timeout(600)
@pytest.mark.parametrize("scenario, seeds", [("transport", 120), ("visit", 60), ("sweep", 12)])
def test_the_fired_faults_meet_every_minimum(scenario: str, seeds: int, tmp_path: Path):
    summary = hunt(load(scenario), None, range(1, seeds + 1), out_dir=tmp_path, shrink_seeds=0)
    d = summary["distribution"]
    assert d["seeds"] == seeds
    assert d["seeds_with_3_to_10_fired"] >= 0.95 * seeds, d["fired_per_seed"]
    assert max(int(k) for k in d["fired_per_seed"]) <= 10
    assert d["seeds_with_a_leader_hit"] == seeds
    assert d["seeds_with_overlap"] > seeds / 2
    assert d["seeds_with_a_partition"] >= seeds / 3
    assert d["faults_fired"] >= 0.7 * d["faults_drawn"]
    assert len(list(tmp_path.glob("seed-*.toml"))) == seeds


def test_seed_figures_count_only_what_fired_on_the_role():
    run = {"seed": 1, "sim_s": 10.0, "faults": [
        {"target": "r1", "roles": {"society_leader_terms": [2], "teams": [], "held": []}},
        {"target": "r2", "roles": {"society_leader_terms": [], "teams": [], "held": []}}],
        "fired": [{"t_s": 1.0, "fault": 0, "action": "kill", "role": "society_leader", "level": None, "targets": ["r1"]},
                  {"t_s": 2.0, "fault": 1, "action": "kill", "role": "holder", "level": None, "targets": ["r2"]},
                  {"t_s": 3.0, "fault": 2, "action": "pause", "role": "team_leader", "level": 2, "targets": [],
                   "skipped": "no team_leader to aim at"},
                  {"t_s": 4.0, "fault": 0, "action": "start", "end_of": "kill", "targets": ["r1"]}]}
    f = fired(run)
    assert [(x["role"], x["held"], x["end_s"]) for x in f] == [("society_leader", True, 4.0), ("holder", False, None)]
    fig = seed_figures(draw(1, SWEEP), run)
    assert fig["n_fired"] == 1 and fig["leader"] and not fig["partition"] and fig["n_skipped"] == 2
    d = distribution([fig])
    assert d["fired_per_seed"] == {"1": 1} and d["seeds_with_3_to_10_fired"] == 0


def test_chaos_random_in_the_sim_prints_the_distribution_and_writes_files_that_replay(tmp_path: Path):
    from typer.testing import CliRunner

    from hwrom.cli.main import app

    r = CliRunner().invoke(app, ["chaos", "-s", "transport", "--nemesis", "random", "--sim", "--seed", "4",
                                 "--seeds", "2", "--shrink", "0", "--runs-dir", str(tmp_path)])
    out = " ".join(r.output.split())  # the console wraps its lines
    assert "fault starts fired on a robot holding the role" in out and "Traceback" not in out, out
    files = sorted((tmp_path / "nemesis-transport-random").glob("seed-*.toml"))
    assert [f.name for f in files] == ["seed-4.toml", "seed-5.toml"]
    again = CliRunner().invoke(app, ["chaos", "-s", "transport", "--nemesis", str(files[0]), "--sim"])
    assert "seeds 4..4" in again.output and "1 runs: 1 finished" in again.output and again.exit_code in (0, 1)


def test_a_given_nemesis_is_named_in_the_summary(tmp_path: Path):
    summary = hunt(load("visit"), load_nemesis("transport"), range(1, 2), out_dir=tmp_path, shrink_seeds=0)
    assert summary["nemesis"] == "transport" and "distribution" not in summary
