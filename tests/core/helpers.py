"""Helpers to drive one core object by hand and read what it asked for, and a small simulated society."""

from __future__ import annotations

from robot_agent.core import Execute, Record, Send
from robot_agent.core.outbox import Outbox
from robot_agent.simnet import SimNet


def sent(port: Outbox, kind: str | None = None) -> list:
    """Messages the port was asked to send (and clears nothing)."""
    return [e.msg for e in port.effects if isinstance(e, Send) and (kind is None or e.msg.kind == kind)]


def sends(port: Outbox, kind: str | None = None) -> list[Send]:
    return [e for e in port.effects if isinstance(e, Send) and (kind is None or e.msg.kind == kind)]


def executes(port: Outbox) -> list[str]:
    return [e.task.id for e in port.effects if isinstance(e, Execute)]


def records(port: Outbox, name: str) -> list[dict]:
    return [e.data for e in port.effects if isinstance(e, Record) and e.name == name]


def clear(port: Outbox) -> None:
    """The driver took the effects (and sent them): deadlines made so far may now be armed."""
    port.drain()
    port.local.clear()


def society(n: int, seed: int = 0, voters: int | tuple[str, ...] = 5) -> SimNet:
    """``n`` robots ``r01``.. on a line, 1.5 m apart, once they agree on one society leader (``voters``: the
    first roster, as :class:`SimNet` takes it)."""
    net = SimNet(seed=seed, voters=voters)
    for i in range(1, n + 1):
        net.add_robot(f"r{i:02d}", (1.5 * i, 1.0))
    assert net.run_until(lambda: len(net.leaders()) == 1 and len(
        {r.core.society.leader for r in net.robots.values()}) == 1, 5.0)
    return net


def events(net: SimNet, name: str, **match) -> list:
    """The simulated network's log entries called ``name`` whose data has every ``match``."""
    return [e for e in net.log if e.name == name and all(e.data.get(k) == v for k, v in match.items())]
