"""The history model on a real recorded run: pursuit, 12 robots, the leader of team capture-e3 killed.

The fixture (tests/view/fixtures/pursuit-kill) is a run directory of
`hwrom chaos -s pursuit --nemesis N` with N killing a level-1 team leader at +8 s: every
process's events file and scenario.json.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from hwrom.view.history import History, HistoryError, load

RUN = Path(__file__).parent / "fixtures" / "pursuit-kill"


@pytest.fixture(scope="module")
def hist() -> History:
    return load(RUN)


def kill_t(h: History) -> float:
    return next(f["t"] for f in h.faults() if f["action"] == "kill")


def test_the_killed_team_leaders_successor_leads_its_team_in_a_new_term(hist: History) -> None:
    k = kill_t(hist)
    before, after = hist.state_at(k - 0.5)["tree"], hist.state_at(k + 1.0)["tree"]
    (team,) = [c for c in before["children"] if c["id"] == "capture-e3"]
    assert (team["leader"], team["term"]) == ("r03", 1) and "r03" in team["members"]
    (team,) = [c for c in after["children"] if c["id"] == "capture-e3"]
    assert (team["leader"], team["term"]) == ("r02", 2)
    assert {t["id"]: t["holder"] for t in team["tasks"]}["capture-e3.0"] == "r11"  # r03's slot given again
    assert before["leader"] == after["leader"] == "r01" and after["term"] == 2


def test_robots_take_their_teams_colour_and_leaders_are_marked(hist: History) -> None:
    s = hist.state_at(30.0)
    robots = {b["id"]: b for b in s["bodies"] if b["kind"] == "robot"}
    assert len(robots) == 12 and s["team_order"] == ["capture-e3", "capture-e2", "capture-e1"]
    assert robots["r08"]["team"] == "capture-e2" and robots["r08"]["leader"] == "team"
    assert robots["r01"]["leader"] == "society" and robots["r01"]["team"] == "capture-e1"  # it holds capture-e1.0
    assert robots["r03"]["dead"] and robots["r03"]["team"] is None
    assert {r["target"] for r in s["rings"]} == {"e1", "e2", "e3"}


def test_bodies_move_between_traces_and_heading_follows_velocity(hist: History) -> None:
    times = hist.frame_times()
    assert len(times) > 200 and max(b - a for a, b in zip(times, times[1:])) < 1.0  # 5 Hz traces
    a, b = times[100], times[101]
    mid = {x.id: x for x in hist.bodies_at((a + b) / 2)}
    pa, pb = ({x.id: x for x in hist.bodies_at(t)} for t in (a, b))
    moved = [i for i in pa if abs(pa[i].x - pb[i].x) > 0.01]
    assert moved
    for i in moved:
        assert min(pa[i].x, pb[i].x) <= mid[i].x <= max(pa[i].x, pb[i].x)
    e = next(x for x in hist.bodies_at(a) if x.kind == "evader" and abs(x.vx) + abs(x.vy) > 0.1)
    assert abs(e.heading) > 0 or e.vx > 0


def test_income_and_task_states_follow_the_done_events(hist: History) -> None:
    end = hist.state_at(hist.duration)
    assert set(end["income"]) >= {"r02", "r08", "r12", "r11"}
    assert end["income"]["r11"] == pytest.approx(0.780561, abs=1e-3)
    assert all(c["state"] == "done" for c in end["tree"]["children"])
    assert sum(b["captured"] for b in end["bodies"]) == 3
    early = hist.state_at(5.0)
    assert early["tree"]["children"] == [] and not any(b["captured"] for b in early["bodies"])


def test_the_timeline_has_the_election_the_fault_the_successor_and_the_captures(hist: History) -> None:
    names = [(e["name"], e["text"]) for e in hist.timeline()]
    assert [n for n, _ in names].count("elected") == 1  # twelve robots recorded it; shown once
    assert ("fault", "fault: kill r03") in names and ("team_elected", "r02 leads capture-e3 after r03") in names
    assert [n for n, _ in names].count("capture") == 3
    k = kill_t(hist)
    assert all(e["t"] > k for e in hist.timeline(since=k))
    elected = next(e for e in hist.timeline() if e["name"] == "team_elected")
    team = hist.state_at(elected["t"])["tree"]["children"][0]  # a click on the entry shows its outcome
    assert (team["leader"], team["term"]) == ("r02", 2)


def test_a_killed_run_replays_up_to_its_end_and_live_events_extend_it(tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(RUN, run)
    world = run / "world.events.jsonl"
    lines = world.read_text().splitlines()
    world.write_text("\n".join(lines[: len(lines) // 2]) + "\n" + lines[len(lines) // 2][:40])  # cut mid-line
    h = load(run)
    assert h.state_at(h.duration)["bodies"]  # the half-written last line is skipped, the rest is there
    last = max(h.frame_times())
    later = [json.loads(x) for x in lines[len(lines) // 2:] if '"trace"' in x]
    h.extend(later)
    assert max(h.frame_times()) > last + 5


def test_state_at_is_the_same_however_it_is_reached(hist: History) -> None:
    fresh = load(RUN)
    for t in (40.0, 12.0, 17.1, 50.0):
        assert hist.state_at(t) == fresh.state_at(t)


def test_a_directory_without_events_is_a_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(HistoryError, match="holds no events"):
        load(tmp_path)
    with pytest.raises(HistoryError, match="not a run directory"):
        load(tmp_path / "missing")
