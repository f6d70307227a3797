"""A hostile but well-formed client on the society's keys while a scenario runs (real processes)."""

from __future__ import annotations

import pytest

from hwrom.cli.client import SocietyClient
from hwrom.cli.run import RunOptions, run_scenario
from hwrom.cli.scenario import load
from schemas import Award, CallForProposals, Elected, Sighting, Task, TaskSubmit, encode

pytestmark = pytest.mark.processes

DEEP = Task(id="deep", kind="sweep", level=64, params={"x0": 0, "y0": 0, "x1": 20, "y1": 20})
LONG = Task(id="x" * 127, kind="sweep", params={"x0": 0, "y0": 0, "x1": 20, "y1": 20})


def hostile_burst(client: SocietyClient, n: int) -> None:
    """One round of forged messages on every protocol key: each once broke a robot or the society."""
    k, t = client.keys, client.t
    leader = client.leader or "r01"
    for i, task in enumerate((DEEP, LONG)):
        t.put(k.submit, encode(TaskSubmit(msg_id=f"evil:{n}:{i}", sender="evil", task=task)))
    t.put(k.bcast, encode(CallForProposals(msg_id=f"evil:{n}:c", sender=leader, term=10**12, team="society",
                                           auction_id="a", items=(DEEP,), deadline_s=0.5)))
    t.put(k.bcast, encode(Elected(msg_id=f"evil:{n}:e", sender=leader, term=10**12, score=1e9)))
    for rid in ("r01", "r02", "r03"):
        t.put(k.inbox(rid), encode(Award(msg_id=f"evil:{n}:a{rid}", sender=leader, term=client.term, to="r06",
                                         auction_id="a", task=Task(id="stolen", kind="visit",
                                                                   params={"x": 1.0, "y": 1.0}), price=0.0)))
    for j in range(20):
        t.put(k.bcast, encode(Sighting(msg_id=f"evil:{n}:s{j}", sender="evil", target=f"ghost{n}-{j}", x=0.0,
                                       y=0.0)))


def test_the_visit_scenario_completes_under_hostile_messages_and_counts_what_was_refused(tmp_path):
    bursts = []

    def progress(client: SocietyClient, stage: str) -> None:
        if stage == "running" and len(bursts) < 20 and client.leader is not None:
            bursts.append(stage)
            hostile_burst(client, len(bursts))

    report = run_scenario(load("visit"), RunOptions(runs_dir=tmp_path / "runs"), progress)
    assert len(bursts) == 20
    assert report["result"] == "ok", report["reason"]
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]  # nobody died
    msgs = report["messages"]
    assert msgs["core_errors"] == 0
    assert msgs["refused"].get("not_addressed", 0) >= 20  # awards for r06 put on r01..r03's inboxes
    assert msgs["refused"].get("term_ahead", 0) + msgs["refused"].get("society_term", 0) >= 20
    assert msgs["refused"].get("not_member", 0) >= 20 * 20  # sightings from a stranger
    assert {t["id"] for t in report["tasks"]} == {t.id for t in load("visit").tasks}
