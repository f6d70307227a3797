"""The page in a real browser on a live pursuit run (real processes): moving robots, a capture, a killed
team leader's successor in the tree within 2 s of its election, and the page at t against the history at t.

The run is `hwrom up -s pursuit --view` (its own view process answers too); the page under test is
served in this process, so that every put it could make on the society's keys is counted: none.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from hwrom.view.history import load
from hwrom.view.server import ViewOptions
from hwrom_net import transport

from ..conftest import wait_until
from .conftest import wait_http
from .test_page_playback import assert_matches, seek, shown

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]


def team_elected(run_dir: Path, team: str, after: float, not_by: str) -> dict | None:
    """The first election of a new leader of ``team`` after ``after`` (wall-clock s) other than ``not_by``."""
    for e in load(run_dir).events:
        d = e.get("data") or {}
        if e.get("name") == "team_elected" and d.get("team") == team and e["ts"] > after and d.get("leader") != not_by:
            return e
    return None


def test_a_live_pursuit_run_in_the_browser(spawner, serve, page, tmp_path: Path, monkeypatch) -> None:
    puts: list[str] = []
    monkeypatch.setattr(transport.Publisher, "put", lambda self, data: puts.append("publisher"))
    monkeypatch.setattr(transport.Transport, "put", lambda self, key, data: puts.append(key))
    runs = tmp_path / "runs"
    spawner.spawn("up", "hwrom.cli.main", "up", "-s", "pursuit", "--runs-dir", str(runs), "--view")
    assert wait_until(lambda: "view: http" in spawner.log("up"), 60), spawner.log("up")
    url = re.search(r"view: (http://\S+/)", spawner.log("up")).group(1)
    (run_dir,) = runs.iterdir()
    try:
        assert wait_http(url + "api/meta", 60)["live"] is True  # `hwrom up --view`'s own page answers
    except OSError as exc:
        view_log = (run_dir / "view.log").read_text(errors="replace")
        raise AssertionError(f"hwrom up --view's page did not answer: {exc}\n{view_log}") from None

    served = serve(run_dir, ViewOptions(allow_faults=True))
    page.goto(served.url)
    page.wait_for_function("() => document.querySelectorAll('#arena g.robot').length === 12", timeout=20000)
    assert page.locator("#mode").text_content() == "live"
    a = shown(page)
    page.wait_for_function("(t) => Number(document.body.dataset.t) > t + 0.5", arg=a["t"], timeout=5000)
    b = shown(page)
    pa, pb = ({x["id"]: (x["x"], x["y"]) for x in s["bodies"]} for s in (a, b))
    assert any(abs(pa[i][0] - pb[i][0]) + abs(pa[i][1] - pb[i][1]) > 0.05 for i in pa if i in pb)

    # a capture team forms; kill its leader from the page (hwrom fault's code) and watch the successor
    page.wait_for_function("() => [...document.querySelectorAll('#tree .node[data-level=\"1\"]')]"
                           ".some(n => n.dataset.state === 'active' && n.dataset.leader !== '')", timeout=60000)
    society = page.evaluate("() => document.querySelector('#tree .node[data-level=\"0\"]').dataset.leader")
    team, leader = page.evaluate("""(soc) => { const n = [...document.querySelectorAll('#tree .node[data-level="1"]')]
        .find(n => n.dataset.state === 'active' && n.dataset.leader !== soc) || document.querySelector(
        '#tree .node[data-level="1"]'); return [n.dataset.id, n.dataset.leader]; }""", society)
    page.select_option("#fault-action", "kill")
    page.select_option("#fault-robot", leader)
    killed_at = time.time()
    page.click("#faults button[type=submit]")
    page.wait_for_function("() => document.getElementById('fault-result').textContent.includes('SIGKILL')",
                           timeout=10000)
    assert wait_until(lambda: team_elected(run_dir, team, killed_at, leader) is not None, 30), \
        f"no successor elected for {team}"
    ev = team_elected(run_dir, team, killed_at, leader)
    successor, term = ev["data"]["leader"], int(ev["term"])
    assert successor != leader and term >= 2
    sel = f'#tree .node[data-id="{team}"][data-leader="{successor}"][data-term="{term}"]'
    assert wait_until(lambda: page.locator(sel).count() == 1, max(0.0, ev["ts"] + 2.0 - time.time()), poll_s=0.02), \
        f"the tree did not show {successor} leading {team} in term {term} within 2 s of its election"
    page.locator("#timeline li.fault").first.wait_for(timeout=5000)

    page.locator("#timeline li.capture").first.wait_for(timeout=120000)
    # the page at a moment of the live run, against the history of the run directory at that moment
    t = max(1.0, shown(page)["t"] - 2.0)
    seek(page, t)
    now = shown(page)
    assert_matches(now, load(run_dir).state_at(now["t"]))
    assert page.locator("#mode").text_content() == "live run, looking back"
    page.click("#follow")
    page.wait_for_function("(t) => Number(document.body.dataset.t) > t + 1", arg=now["t"], timeout=5000)
    items = page.evaluate("() => [...document.querySelectorAll('#timeline li')].map(li => li.textContent)")
    assert len(items) == len(set(items)), "a timeline entry was pushed twice"
    assert puts == []  # the viewer put nothing on the society's keys (the kill is a signal)
