"""The colours every view draws with: a team's is its place in the order teams formed."""

from __future__ import annotations

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
           "#7f7fff", "#ff4f9f")
IDLE = "#9a9a9a"  #: a robot in no team
FAULT = "#d62728"  #: a fault's mark


def team_colour(team: str | None, order: list[str]) -> str:
    if team is None or team not in order:
        return IDLE
    return PALETTE[order.index(team) % len(PALETTE)]
