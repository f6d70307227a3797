"""Building synthetic run histories for the checker's tests."""

from __future__ import annotations

T0 = 1_800_000_000.0


def ev(t: float, robot: str, name: str, term: int = 0, /, **data) -> dict:
    """One run event at ``t`` seconds after T0."""
    return {"kind": "event", "ts": T0 + t, "robot": robot, "term": term, "name": name, "data": data}


def fault(t: float, action: str, target: str, **data) -> dict:
    return ev(t, "harness", "fault", action=action, target=target, **data)


def ordered(*events: dict) -> list[dict]:
    return sorted(events, key=lambda e: e["ts"])


def tick(robot: str, until: float, every: float = 0.5, start: float = 0.0) -> list[dict]:
    """A live robot's background events (bids), so the history runs on."""
    n = int((until - start) / every)
    return [ev(start + i * every, robot, "bid", 1) for i in range(n + 1)]
