"""The robot's loop after its process did not run: tokens that go and come back as the session does are settled."""

from __future__ import annotations

from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming
from robot_agent.agent import RESUME_SETTLE_S, AgentOptions, RobotAgent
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
    a._settled(10.0 + RESUME_SETTLE_S)
    assert not a._held_downs and a.core.alive == {"r01", "r02"}  # still gone once it closed: really gone
    a.events.close()


def test_outside_the_settling_a_token_that_goes_is_a_member_down_at_once(tmp_path):
    a = agent(tmp_path)
    a._handle_item(Incoming("alive", a.keys.alive("r02"), alive=False), 10.0)
    assert a.core.alive == {"r01", "r03"} and not a._held_downs
    a.events.close()
