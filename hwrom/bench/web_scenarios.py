"""The unbalanced sweeps ``hwrom bench web`` measures, and their seeds: fixed before any tuning.

``web-big``: four sibling regions, one four times larger than the others. ``web-cluster``: four
equal regions, the robots clustered at the west side. Both are built-in scenarios
(``hwrom/cli/scenarios/``); every seed is run with the horizontal web off and on.
"""

from __future__ import annotations

SCENARIOS = ("web-big", "web-cluster")  #: built-in scenario names
SEEDS = (1, 2, 3, 4, 5)  #: the seeds of every run, web off and on alike
