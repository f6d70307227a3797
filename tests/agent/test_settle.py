"""The robot's loop after its process did not run: tokens that go and come back as the session does are settled."""

from __future__ import annotations

from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming
from robot_agent.agent import RESUME_SETTLE_MAX_S, RESUME_SETTLE_S, AgentOptions, RobotAgent
from robot_agent.simnet import make_profile
from schemas import Norms


class Wire:
    """What the agent puts, kept (no Zenoh: the loop's handling of items is what is tested here)."""

    def __init__(self) -> None:
        self.puts: list[str] = []

    def put(self, key: str, payload: bytes) -> None:
        self.puts.append(key)


def agent(tmp_path) -> RobotAgent:
    a = RobotAgent(make_profile("r01"), Keys("t"), Norms(), AgentOptions(log_dir=tmp_path))
    a.transport = Wire()  # type: ignore[assignment]
    keys = a.keys
    for r in ("r02", "r03"):
        a._handle_item(Incoming("alive", keys.alive(r), alive=True), 0.0)
    return a


def test_tokens_back_within_the_settling_never_went_and_one_still_gone_after_it_did(tmp_path):
    a = agent(tmp_path)
    keys = a.keys
    a._settle_until = 10.0 + RESUME_SETTLE_S  # the loop saw it had been stopped, at 10.0
    for r in ("r02", "r03"):  # its session expired: every token goes, then comes back as it reconnects
        a._handle_item(Incoming("alive", keys.alive(r), alive=False), 10.001)
    a._handle_item(Incoming("alive", keys.alive("r02"), alive=True), 10.006)
    assert a.core.alive == {"r01", "r02", "r03"} and a.counters["member_down_settled"] == 1
    a._settled(10.2)
    assert set(a._held_downs) == {"r03"} and "r03" in a.core.alive  # not yet: the window is open
    a._settled(10.001 + RESUME_SETTLE_S)  # (the burst's last going opened its own settling)
    assert not a._held_downs and a.core.alive == {"r01", "r02"}  # still gone once it closed: really gone
    a.events.close()


def test_the_settling_lasts_as_long_as_the_stop_and_stretches_over_a_late_burst(tmp_path):
    """A session that expired during a 2 s stop reconnects late on a starved CPU: its tokens' going may come
    after the first half second, and their return later still (a fresh clone's CI saw members down)."""
    a = agent(tmp_path)
    keys = a.keys
    a.core.resumed = lambda stopped_s, now: None  # type: ignore[method-assign]  # only the loop's side here
    a._stalled(2.0, 10.0)
    assert a._settle_until == 10.0 + min(2.0, RESUME_SETTLE_MAX_S)
    a._handle_item(Incoming("alive", keys.alive("r02"), alive=False), 11.8)
    a._handle_item(Incoming("alive", keys.alive("r03"), alive=False), 11.9)
    a._settled(12.1)  # past the stop's own settling, but the burst's is open
    assert set(a._held_downs) == {"r02", "r03"} and a.core.alive == {"r01", "r02", "r03"}
    for r in ("r02", "r03"):
        a._handle_item(Incoming("alive", keys.alive(r), alive=True), 12.3)
    a._settled(13.0)
    assert a.core.alive == {"r01", "r02", "r03"} and a.counters["member_down_settled"] == 2
    a._stalled(0.6, 20.0)  # as long as the stop
    assert a._settle_until == 20.6
    a._stalled(30.0, 40.0)  # a long one, not longer than the bound
    assert a._settle_until == 40.0 + RESUME_SETTLE_MAX_S
    a.events.close()


def test_outside_the_settling_a_token_that_goes_is_a_member_down_at_once(tmp_path):
    a = agent(tmp_path)
    a._handle_item(Incoming("alive", a.keys.alive("r02"), alive=False), 10.0)
    assert a.core.alive == {"r01", "r03"} and not a._held_downs
    a.events.close()


def test_a_stop_while_handling_a_message_is_left_out_of_the_cores_clock(tmp_path, monkeypatch):
    """SIGSTOP comes at any instruction: stopped while handling (not while waiting), the loop saw no overrun
    of its wait and the core took the stop for its peers' silence (it suspected every leader it had not
    heard). The loop measures its whole round now."""
    import queue
    import threading

    import robot_agent.agent as agent_mod

    clock = [100.0]
    monkeypatch.setattr(agent_mod.time, "monotonic", lambda: clock[0])
    a = RobotAgent(make_profile("r01"), Keys("t"), Norms(), AgentOptions(log_dir=tmp_path, fixed_pose=(0.0, 0.0)))

    class Transport(Wire):
        inbox: queue.Queue = queue.Queue()
    a.transport = Transport()  # type: ignore[assignment]
    a._out_keys, a._inbox_keys = {"bcast": a.keys.bcast, "status": a.keys.status}, {}
    stop = threading.Event()

    def handle(item, now):  # the process is stopped for 3 s in the middle of handling this item
        clock[0] += 3.0
        stop.set()  # the loop ends after this round
    monkeypatch.setattr(a, "_handle", handle)
    a.transport.inbox.put(Incoming("proto", a.keys.bcast, b"{}"))
    a.run(stop)
    assert a.core._stopped_s >= 3.0 - 0.2, a.core._stopped_s
    a.events.close()
