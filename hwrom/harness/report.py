"""A history's check and fault figures as one JSON-able report (pure)."""

from __future__ import annotations

from .check import INVARIANTS, Limits, check
from .history import lives
from .recovery import fault_metrics, summary


def history_report(events: list[dict], limits: Limits = Limits(), max_witnesses: int = 50) -> dict:
    """``ok``, per-invariant ``violations`` counts, their details (at most ``max_witnesses`` listed),
    ``faults`` (per fault detect/recover times) and their per-action ``fault_summary``."""
    result = check(events, limits)
    faults = fault_metrics(events, lives(events))
    t0 = result.t0
    sources = sorted({e.get("robot") for e in events if isinstance(e.get("robot"), str)})
    return {
        "ok": result.ok,
        "events": len(events),
        "start_ts": t0,  #: ts of the first event: every ``at_s`` counts from it
        "sources": sources,
        "span_s": round(float(events[-1]["ts"]) - t0, 3) if events else 0.0,
        "limits": {"settle_s": limits.settle_s, "reaward_s": limits.reaward_s},
        "invariants": list(INVARIANTS),
        "violations": result.counts,
        "violations_total": len(result.violations),
        "orphans_pending_at_end": result.pending_orphans,
        "violation_details": [v.to_json(t0) for v in result.violations[:max_witnesses]],
        #: two holders of one task, or a frozen leader and its successor, that settled within ``settle_s``
        "settled_double_holdings": len(result.settled),
        "settled_details": [v.to_json(t0) for v in result.settled[:max_witnesses]],
        "faults": faults,
        "fault_summary": summary(faults),
    }
