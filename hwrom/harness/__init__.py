"""The fault harness: inject faults into a society, record one history, check invariants on it.

* :mod:`harness.history` and :mod:`harness.check`: the history as intervals, and the invariants
  (pure functions over run events);
* :mod:`harness.recovery`: per fault, time to detect and to recover;
* :mod:`harness.report`: all of it as one JSON-able report;
* :mod:`harness.faults`: injecting faults into a running society (signals, the world's faults);
* :mod:`harness.nemesis`: TOML fault schedules; :mod:`harness.chaos`: a run under one;
  :mod:`harness.sim`: the same schedules on the simulated network.

See docs/harness.md.
"""
