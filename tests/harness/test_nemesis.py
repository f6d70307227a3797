"""Nemesis files: validation with one-line errors, timing, aiming by role, and the seeded driver."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.harness.driver import Driver
from hwrom.harness.nemesis import FaultSpec, Nemesis, NemesisError, OrgView, builtin_names, load, org_view, pick, plan
from hwrom.cli.main import app

runner = CliRunner()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "n.toml"
    p.write_text(text)
    return p


def test_the_shipped_nemesis_files_load():
    assert {"pursuit", "sweep", "transport"} <= set(builtin_names())
    for name in builtin_names():
        assert load(name).fault


@pytest.mark.parametrize("body, field, words", [
    ('action = "kill"\nat_s = 1\nevery_s = 2', "fault.0", "exactly one of at_s"),
    ('action = "explode"\nat_s = 1', "fault.0.action", "'kill'"),
    ('action = "kill"\ntarget = "team_leader"\nat_s = 1', "fault.0", "needs level"),
    ('action = "pause"\nat_s = 1', "fault.0", "needs duration_s"),
    ('action = "kill"\nat_s = 1\ncolour = "red"', "fault.0.colour", "Extra inputs"),
    ('action = "kill"\nat_s = -1', "fault.0.at_s", "greater than or equal"),
    ('action = "battery"\nvalue = 3\nat_s = 1', "fault.0", "0..1"),
    ('action = "partition"\ntarget = "minority"\nvalue = 1.5\nat_s = 1', "fault.0", "radio group"),
    ('action = "kill"\ntarget = "robot"\nat_s = 1', "fault.0", "robot (an id)"),
])
def test_a_bad_fault_line_is_a_one_line_error_naming_the_field(tmp_path: Path, body: str, field: str, words: str):
    with pytest.raises(NemesisError) as e:
        load(write(tmp_path, f"[[fault]]\n{body}\n"))
    msg = str(e.value)
    assert f"field {field}:" in msg and words in msg and "\n" not in msg


def test_a_file_without_faults_or_not_toml_or_missing_is_an_error(tmp_path: Path):
    with pytest.raises(NemesisError, match="field fault"):
        load(write(tmp_path, 'name = "x"\n'))
    with pytest.raises(NemesisError, match="not valid TOML"):
        load(write(tmp_path, "[[fault]\n"))
    with pytest.raises(NemesisError, match="no such file.*built-in: forge, hostile, pursuit"):
        load(tmp_path / "nope.toml")


def test_plan_expands_rates_within_their_window_and_the_horizon():
    nem = Nemesis(fault=(FaultSpec(action="kill", at_s=3.0),
                         FaultSpec(action="pause", every_s=10.0, from_s=2.0, until_s=35.0, duration_s=1.0)))
    assert [(p.t, p.spec.action) for p in plan(nem, 100)] == [(2.0, "pause"), (3.0, "kill"), (12.0, "pause"),
                                                              (22.0, "pause"), (32.0, "pause")]
    assert [p.t for p in plan(nem, 13)] == [2.0, 3.0, 12.0]


VIEW = OrgView(alive=("r01", "r02", "r03", "r04", "r05", "r06", "r07"), society_leader="r01",
               team_leaders={1: ("r01",), 2: ("r02", "r03")})


@pytest.mark.parametrize("spec, expect", [
    (dict(target="society_leader"), {("r01",)}),
    (dict(target="team_leader", level=2), {("r02",), ("r03",)}),
    (dict(target="team_leader", level=3), {()}),  # no team there: vacant
    (dict(target="robot", robot="r05"), {("r05",)}),
])
def test_pick_aims_at_the_role(spec, expect):
    s = FaultSpec(action="kill", at_s=0, **spec)
    assert {pick(s, VIEW, random.Random(i)) for i in range(20)} <= expect


def test_members_lead_nothing_and_minorities_and_majorities_have_their_size():
    rng = random.Random(1)
    members = {pick(FaultSpec(action="kill", at_s=0, target="member"), VIEW, rng)[0] for _ in range(50)}
    assert members == {"r04", "r05", "r06", "r07"}
    assert len(pick(FaultSpec(action="pause", at_s=0, target="minority", duration_s=1), VIEW, rng)) == 3
    assert len(pick(FaultSpec(action="pause", at_s=0, target="majority", duration_s=1), VIEW, rng)) == 4
    assert pick(FaultSpec(action="kill", at_s=0, target="society_leader"), VIEW, rng, exclude={"r01"}) == ()


def run_driver(nem: Nemesis, seed: int, until: float) -> tuple[list[tuple], list[dict]]:
    done: list[tuple] = []
    d = Driver(nem, seed, horizon_s=100)
    t_ms = 0
    while t_ms <= until * 1000:
        d.step(t_ms, lambda: VIEW, lambda a, r, active, v: done.append((t_ms / 1000, a, r, active)))
        t_ms += 500
    return done, d.log


def test_the_driver_fires_on_time_ends_faults_after_their_duration_and_replays_by_seed():
    nem = Nemesis(fault=(FaultSpec(action="kill", target="member", at_s=1.0, duration_s=2.0),
                         FaultSpec(action="pause", target="random", every_s=4.0, from_s=0.5, until_s=9.0,
                                   duration_s=1.0),
                         FaultSpec(action="kill", target="team_leader", level=5, at_s=2.0)))
    done, log = run_driver(nem, 7, 10)
    kills = [x for x in done if x[1] in ("kill", "start")]
    assert [x[1] for x in kills] == ["kill", "start"] and kills[1][0] - kills[0][0] == 2.0
    assert kills[0][2] == kills[1][2]  # the same robot comes back
    pauses = [x for x in done if x[1] in ("pause", "resume")]
    assert [x[1] for x in pauses] == ["pause", "resume"] * 3
    assert any(e.get("skipped") == "no team_leader to aim at" for e in log)
    assert run_driver(nem, 7, 10)[0] == done  # same seed, same faults
    assert any(run_driver(nem, s, 10)[0] != done for s in range(8, 20))


def test_end_all_ends_pauses_and_world_faults_but_leaves_the_dead_dead():
    nem = Nemesis(fault=(FaultSpec(action="pause", target="robot", robot="r02", at_s=0, duration_s=50),
                         FaultSpec(action="kill", target="robot", robot="r03", at_s=0, duration_s=50),
                         FaultSpec(action="actuator", target="robot", robot="r04", at_s=0, duration_s=50)))
    done: list[tuple] = []
    d = Driver(nem, 0, 100)
    hands = lambda a, r, active, v: done.append((a, r, active))  # noqa: E731
    d.step(0, lambda: VIEW, hands)
    d.end_all(hands)
    assert done[3:] == [("resume", "r02", False), ("actuator", "r04", False)]
    assert d.next_due_ms() is None


def test_due_times_are_whole_milliseconds_so_a_clock_that_subtracts_its_start_still_reaches_them():
    nem = Nemesis(fault=(FaultSpec(action="kill", target="member", at_s=3.1, duration_s=0.7),
                         FaultSpec(action="pause", target="member", every_s=0.1, from_s=0.2, until_s=0.5,
                                   duration_s=0.0001)))
    assert (2 + 3.1) - 2 < 3.1  # the float clock the schedule must not depend on
    assert [p.t_ms for p in plan(nem, 100)] == [200, 300, 400, 3100]  # 0.2 + 3 * 0.1 == 0.5 is not a fourth
    d = Driver(nem, 0, 100)
    d.step(3100, lambda: VIEW, lambda *a: None)
    assert d.next_due_ms() == 3800  # the kill's end: exact, not 3.1 + 0.7 in floats
    assert [e["t_s"] for e in d.log if "end_of" not in e] == [0.2, 0.3, 0.4, 3.1]


def test_chaos_with_a_bad_nemesis_is_a_one_line_error(tmp_path: Path):
    r = runner.invoke(app, ["chaos", "-s", "visit", "--nemesis", str(write(tmp_path, "[[fault]]\naction = 1\n"))])
    assert r.exit_code == 2 and "field fault.0.action" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["chaos", "-s", "visit", "--nemesis", "nope"])
    assert r.exit_code == 2 and "no such file" in r.output


def test_a_holder_is_a_member_that_holds_a_leaf_of_the_organisation():
    from schemas import OrgNode

    leaf = lambda ros, robot: OrgNode(id_ros=ros, leader=robot, level=2, goals=(ros,))  # noqa: E731
    team = OrgNode(id_ros="ros-a", leader="r02", level=1, children=(leaf("a.1", "r02"), leaf("a.2", "r03")))
    tree = OrgNode(id_ros="society", leader="r01", level=0, children=(team,))
    view = org_view(tree, ["r01", "r02", "r03", "r04"])
    assert view.holders == ("r02", "r03") and view.team_leaders == {1: ("r02",)}
    holder = FaultSpec(action="kill", at_s=0, target="holder")
    # r02 holds a leaf but leads the team, r04 holds nothing: only r03 is a holder
    assert {pick(holder, view, random.Random(i)) for i in range(20)} == {("r03",)}
    assert pick(holder, view, random.Random(1), exclude={"r03"}) == ()
    member = FaultSpec(action="kill", at_s=0, target="member")
    assert {pick(member, view, random.Random(i)) for i in range(30)} == {("r03",), ("r04",)}


def test_the_hostile_nemesis_is_the_one_issue_21_describes():
    nem = load("hostile")
    starts = [(p.t, p.spec.action, p.spec.target, p.spec.level, p.spec.duration_s) for p in plan(nem, 30)]
    assert starts[:2] == [(3.1, "kill", "society_leader", None, 6.0), (3.1, "kill", "team_leader", 1, 6.0)]
    assert [t for t, a, *_ in starts if a == "pause"] == [7.0, 14.0, 21.0, 28.0]
    assert all(r == "team_leader" and lv == 2 and d == 2.5 for _, a, r, lv, d in starts if a == "pause")
    assert [(t, d) for t, a, r, _, d in starts if a == "kill" and r == "holder"] == [(9.0, None), (18.0, None), (27.0, None)]
    assert [x for x in starts if x[1] in ("partition", "battery")] == [(14.0, "partition", "majority", None, 5.0),
                                                                       (20.0, "battery", "member", None, None)]
    assert [(t, r, d) for t, a, r, _, d in starts if a == "radio"] == [(11.0, "holder", 3.0), (22.0, "holder", 3.0)]
