"""The fault harness: inject faults into a society, record one history, check invariants on it.

* :mod:`hwrom.harness.history` and :mod:`hwrom.harness.check`: the history as intervals, and the invariants
  (pure functions over run events);
* :mod:`hwrom.harness.recovery`: per fault, time to detect and to recover;
* :mod:`hwrom.harness.report`: all of it as one JSON-able report;
* :mod:`hwrom.harness.faults`: injecting faults into a running society (signals, the world's faults);
* :mod:`hwrom.harness.nemesis`: TOML fault schedules; :mod:`hwrom.harness.chaos`: a run under one;
  :mod:`hwrom.harness.sim`: the same schedules on the simulated network.

See docs/harness.md.
"""
