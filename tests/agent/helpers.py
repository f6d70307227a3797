"""Shared helpers of the agent tests."""

from __future__ import annotations

from schemas import Neighbour, Sensing


def sensing(x: float, y: float, *others: tuple[float, float]) -> Sensing:
    """A robot at (``x``, ``y``) hearing neighbours at ``others``."""
    return Sensing(robot="me", seq=1, t=1.0, x=x, y=y,
                   neighbours=tuple(Neighbour(id=f"n{i}", x=a, y=b) for i, (a, b) in enumerate(others)))
