"""The handshake-flood measurement runs and times a valid open (its figures: docs/security.md)."""

from __future__ import annotations

import pytest

from hwrom.bench.flood import measure

pytestmark = pytest.mark.processes


def test_flood_measure_opens_a_valid_client_under_a_light_flood() -> None:
    rows = measure([0.0, 2.0], trials=2, junk="garbage", open_timeout_s=5.0)
    assert [r["rate_per_s"] for r in rows] == [0.0, 2.0]
    assert rows[0]["junk_sent"] == 0 and rows[1]["junk_sent"] >= 1
    assert all(r["failed"] == 0 and len(r["opens_s"]) == 2 for r in rows)
