"""The view server's API: states at t, the fault door (off by default, token, same origin only)."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from hwrom.view.history import load
from hwrom.view.server import ViewOptions

from .conftest import wait_http

RUN = Path(__file__).parent / "fixtures" / "pursuit-kill"


def post(url: str, body: dict, headers: dict) -> tuple[int, dict]:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json", **headers})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as exc:
        return exc.code, json.load(exc)


def test_the_state_at_t_is_the_historys(serve) -> None:
    s = serve(RUN)
    got = wait_http(s.url + "api/state?t=17.5")
    assert got == json.loads(json.dumps(load(RUN).state_at(17.5)))
    try:
        urllib.request.urlopen(s.url + "api/state?t=soon")
        raise AssertionError("a bad t was accepted")
    except urllib.error.HTTPError as exc:
        assert exc.code == 400 and "t: not a number" in exc.read().decode()


def test_faults_are_refused_unless_allowed(serve) -> None:
    calls: list = []
    s = serve(RUN, ViewOptions(), lambda *a: calls.append(a) or (True, "done"))
    meta = wait_http(s.url + "api/meta")
    assert "token" not in meta and meta["faults"] == []
    origin = s.url.rstrip("/")
    code, body = post(s.url + "api/fault", {"action": "kill", "robot": "r01"}, {"Origin": origin})
    assert code == 403 and "--allow-faults" in body["error"] and calls == []


def test_an_allowed_fault_needs_the_session_token_and_the_pages_origin(serve) -> None:
    calls: list = []
    s = serve(RUN, ViewOptions(allow_faults=True), lambda *a: calls.append(a) or (True, "r01 (pid 1): SIGKILL sent"))
    meta = wait_http(s.url + "api/meta")
    token, origin, url = meta["token"], s.url.rstrip("/"), s.url + "api/fault"
    kill = {"action": "kill", "robot": "r01"}
    assert post(url, kill, {"Origin": "http://evil.example", "X-HWROM-Token": token})[0] == 403
    assert post(url, kill, {"X-HWROM-Token": token})[0] == 403  # no origin: not the page
    assert post(url, kill, {"Origin": origin, "X-HWROM-Token": "guess"})[0] == 403
    assert post(url, {"action": "format_disk", "robot": "r01"}, {"Origin": origin, "X-HWROM-Token": token})[0] == 400
    assert calls == []
    code, body = post(url, {**kill, "value": None}, {"Origin": origin, "X-HWROM-Token": token})
    assert code == 200 and body == {"ok": True, "message": "r01 (pid 1): SIGKILL sent"}
    assert calls == [("kill", "r01", True, None)]


def test_a_fault_through_hwrom_faults_code_reports_its_one_line_error(serve, tmp_path: Path) -> None:
    s = serve(RUN, ViewOptions(allow_faults=True))  # the real injector: `hwrom fault`'s own function
    meta = wait_http(s.url + "api/meta")
    code, body = post(s.url + "api/fault", {"action": "kill", "robot": "r99"},
                      {"Origin": s.url.rstrip("/"), "X-HWROM-Token": meta["token"]})
    assert code == 409 and body["ok"] is False and "unknown robot r99" in body["message"]


def test_the_stream_pushes_a_growing_run_and_sends_each_timeline_entry_once(serve, tmp_path: Path) -> None:
    """The rest of the run arrives a file at a time, the newest first (a process whose file came late holds
    older events than the entries already pushed): every entry still reaches the page, once. Before, a push
    looked back only 2 s, and a file that came 40 s behind lost its entries (a fresh clone's CI, by chance)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "scenario.json").write_text((RUN / "scenario.json").read_text())
    files = {p.name: p.read_text().splitlines(keepends=True) for p in RUN.glob("*.events.jsonl")}
    ts = sorted(json.loads(x)["ts"] for lines in files.values() for x in lines)
    cut = ts[0] + 20.0  # the run as it stood 20 s in

    def write(name: str, until: float) -> None:
        (run / name).write_text("".join(x for x in files[name] if json.loads(x)["ts"] <= until))
    for name in files:
        write(name, cut)
    # the world last (its stop ends the stream), the others by their newest event, newest first
    late = sorted((n for n in files if n != "world.events.jsonl"), key=lambda n: -json.loads(files[n][-1])["ts"])
    late.append("world.events.jsonl")
    s = serve(run, ViewOptions(push_hz=20.0))
    pushes = []
    with urllib.request.urlopen(s.url + "api/stream", timeout=10) as r:
        for line in r:
            if line.startswith(b"data: "):
                pushes.append(json.loads(line[6:]))
                if len(pushes) >= 3 and late:
                    write(late.pop(0), ts[-1])  # one more file comes whole, between two pushes
            if pushes and not pushes[-1]["live"]:
                break
    assert not late
    assert pushes[0]["state"]["t"] == pytest.approx(20.0, abs=0.5) and pushes[-1]["state"]["t"] > 50
    entries = [(e["t"], e["text"]) for p in pushes for e in p["timeline"]]
    assert len(entries) == len(set(entries)) == len(load(RUN).timeline())
