"""The page in a real browser on a finished run: the slider and the timeline move map and tree to a moment."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from hwrom.view.history import load

from .conftest import ARTIFACTS

RUN = Path(__file__).parent / "fixtures" / "pursuit-kill"


@pytest.fixture
def finished(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(RUN, run)
    (run / "report.json").write_text(json.dumps({"result": "ok"}))  # what a finished run has
    return run


def shown(page) -> dict:
    """What the page draws now: each body's place and marks, each tree node's leader and term."""
    return page.evaluate("""() => ({
        t: Number(document.body.dataset.t),
        bodies: [...document.querySelectorAll('#arena g[data-id]')].filter(g => g.style.display !== 'none')
            .map(g => ({id: g.dataset.id, x: Number(g.dataset.x), y: Number(g.dataset.y), team: g.dataset.team,
                        leader: g.dataset.leader, transform: g.getAttribute('transform')})),
        nodes: [...document.querySelectorAll('#tree .node')].map(n => ({id: n.dataset.id, leader: n.dataset.leader,
                                                                       term: Number(n.dataset.term)})),
        society: document.getElementById('society').textContent,
    })""")


def nodes_of(tree: dict) -> list[dict]:
    return [{"id": tree["id"], "leader": tree["leader"] or "", "term": tree["term"]}] + \
        [n for c in tree["children"] for n in nodes_of(c)]


def assert_matches(page_state: dict, want: dict) -> None:
    """The page at t against the history at t: positions within 0.5 m, leaders and terms exact."""
    got = {b["id"]: b for b in page_state["bodies"]}
    assert set(got) == {b["id"] for b in want["bodies"]}
    for b in want["bodies"]:
        g = got[b["id"]]
        assert abs(g["x"] - b["x"]) <= 0.5 and abs(g["y"] - b["y"]) <= 0.5, (b, g)
        assert g["team"] == (b["team"] or "") and g["leader"] == (b["leader"] or ""), (b, g)
        tx, ty = map(float, re.match(r"translate\(([-\d.e]+) ([-\d.e]+)\)", g["transform"]).groups())
        assert abs(tx - b["x"]) <= 0.5 and abs(ty - b["y"]) <= 0.5  # drawn where its data says
    key = lambda n: n["id"]  # noqa: E731
    assert sorted(page_state["nodes"], key=key) == sorted(nodes_of(want["tree"]), key=key)


def seek(page, t: float) -> None:
    page.evaluate("(t) => { const s = document.getElementById('slider'); s.value = t; "
                  "s.dispatchEvent(new Event('input')); }", t)
    page.wait_for_function("(t) => Math.abs(Number(document.body.dataset.t) - t) < 0.06", arg=t, timeout=5000)


def test_the_slider_moves_a_finished_run_to_a_chosen_time(serve, page, finished: Path) -> None:
    hist = load(finished)
    served = serve(finished)
    page.goto(served.url)
    page.wait_for_function("() => document.body.dataset.t !== undefined", timeout=10000)
    assert page.locator("#mode").text_content() == "finished run"
    kill = next(f["t"] for f in hist.faults())
    for t in (kill - 1.0, kill + 1.5, 30.0):
        seek(page, t)
        actual_t = shown(page)["t"]
        assert_matches(shown(page), hist.state_at(actual_t))
    before, after = hist.state_at(kill - 1.0), hist.state_at(kill + 1.5)
    assert before["tree"]["children"][0]["leader"] == "r03" and after["tree"]["children"][0]["leader"] == "r02"
    seek(page, kill + 1.5)
    node = page.locator('#tree .node[data-id="capture-e3"]')
    assert node.get_attribute("data-leader") == "r02" and node.get_attribute("data-term") == "2"
    page.screenshot(path=str(ARTIFACTS.mkdir(parents=True, exist_ok=True) or ARTIFACTS / "playback-after-kill.png"))


def test_a_timeline_click_jumps_there_and_play_moves_on(serve, page, finished: Path) -> None:
    served = serve(finished)
    page.goto(served.url)
    item = page.locator("#timeline li.capture").first
    item.wait_for(timeout=10000)
    t = float(item.get_attribute("data-t"))
    item.click()
    page.wait_for_function("(t) => Math.abs(Number(document.body.dataset.t) - t) < 0.06", arg=t, timeout=5000)
    assert page.locator("#timeline li.capture.past").count() >= 1
    seek(page, 10.0)
    page.select_option("#speed", "8")
    page.click("#play")
    page.wait_for_function("() => Number(document.body.dataset.t) > 13", timeout=5000)
    page.click("#play")
