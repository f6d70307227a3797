"""A local run (``hwrom.cli.run``) under a nemesis: faults injected into real processes, then checked.

The nemesis rides the run's loop (``run_scenario``'s ``tick`` hook): each turn it fires what is
due, aiming at roles in the live organisation (the ``org/*`` queryables) and recording each fault
as a ``harness`` event in the run directory. At the end every process's events and the faults
are merged into one history (``events.jsonl``), checked, and the check (violations with their
witnesses, per-fault detect and recover times) goes into ``report.json`` under ``check``.
A ``forge`` fault (:mod:`hwrom.harness.hostile_run`) sends hostile traffic from the harness's own
sessions while it lasts, pumped each turn; what it sent goes under the report's ``hostile``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from hwrom.cli.client import SocietyClient
from hwrom.cli.org import assemble
from hwrom.cli.procs import ProcessGroup
from hwrom.cli.run import Progress, RunOptions, run_scenario
from hwrom_net.eventlog import EventLog, read_run, write_merged
from schemas.scenario import Scenario

from .check import Limits
from .driver import Driver
from .faults import SOURCE, Injector
from .hostile_run import HostileSender, HostileStats, run_keys
from .nemesis import Nemesis, OrgView, org_view
from .report import history_report


class RunNemesis:
    """The ``tick`` a run calls: fires the nemesis against the run's own processes."""

    def __init__(self, nemesis: Nemesis, seed: int, horizon_s: float, keys_dir: Path | None = None) -> None:
        self.driver = Driver(nemesis, seed, horizon_s)
        self.seed, self.keys_dir = seed, keys_dir
        self.run_dir: Path | None = None
        self.forges: dict[str, HostileSender] = {}  #: "mode/robot" -> the forge sending now
        self.hostile = HostileStats()
        self.t0: float | None = None
        self.client: SocietyClient | None = None
        self.group: ProcessGroup | None = None
        self.log: EventLog | None = None
        self.injector: Injector | None = None

    def __call__(self, client: SocietyClient, group: ProcessGroup, run_dir: Path, ending: bool = False) -> None:
        if self.injector is None:
            self.client, self.group, self.t0, self.run_dir = client, group, time.monotonic(), run_dir
            self.log = EventLog(run_dir, SOURCE)
            self.injector = Injector(client.t, client.keys, self.log, pid_of=self._pid_of, restart=self._spawn_again)
        if ending:
            self.driver.end_all(self._do)
            for sender in self.forges.values():
                sender.close()
            self.forges.clear()
            self.log.close()
            return
        for key, sender in list(self.forges.items()):
            try:
                sender.pump(client.term, time.monotonic())
            except Exception as exc:  # noqa: BLE001 - a forge that cannot send is reported, never fatal to the run
                self.hostile.errors.append(f"{key}: {type(exc).__name__}: {exc}")
                self.forges.pop(key).close()
        assert self.t0 is not None
        elapsed_ms = int((time.monotonic() - self.t0) * 1000)  # whole ms, as the schedule's times are
        if (due := self.driver.next_due_ms()) is not None and elapsed_ms >= due:
            self.driver.step(elapsed_ms, self._view, self._do)

    def _view(self) -> OrgView:
        assert self.client is not None
        return org_view(assemble(self.client.org_nodes(timeout_s=0.5)), self.client.alive_robots())

    def _proc(self, robot: str):
        assert self.group is not None
        procs = [p for p in self.group.procs if p.name == robot]
        return procs[-1] if procs else None

    def _pid_of(self, robot: str) -> int | None:
        p = self._proc(robot)
        return p.popen.pid if p is not None and p.popen.poll() is None else None

    def _spawn_again(self, robot: str) -> int:
        """The same robot, same arguments, as a new child of the run (so the run stops it too)."""
        assert self.group is not None
        if self._proc(robot) is None:
            raise ValueError(f"robot {robot} was not started by this run")
        return self.group.start_again(robot).popen.pid

    def _do(self, action: str, robot: str, active: bool, value: float | None) -> None:
        assert self.injector is not None and self.log is not None
        if action == "start":  # the end of a kill that lasts: the robot comes back
            ts = time.time()
            self.log.write_at(ts, "fault", action="start", target=robot, new_pid=self._spawn_again(robot))
            return
        if action.startswith("forge:"):
            self._forge(action.split(":", 1)[1], robot, active, value)
            return
        self.injector.inject(action, robot, active=active, value=value)

    def _forge(self, mode: str, robot: str, active: bool, rate_hz: float | None) -> None:
        """Start or end a forge. Raises: ValueError: an unsecured run (there is nothing to forge against)."""
        assert self.client is not None and self.log is not None and self.run_dir is not None
        key = f"{mode}/{robot}"
        self.log.write_at(time.time(), "fault", action="forge", target=robot, active=active, mode=mode,
                          rate_hz=rate_hz)
        if not active:
            sender = self.forges.pop(key, None)
            if sender is not None:
                sender.close()
            return
        root = run_keys(self.run_dir, self.keys_dir)
        if root is None:
            raise ValueError("a forge needs a secured run (--secure): an unsecured society checks no signature")
        net = self.client.t.net
        self.forges[key] = HostileSender(mode, robot, rate_hz or 1.0, self.client.alive_robots(), self.client.keys,
                                         root, net.connect[0], net.lease_ms, self.seed, self.hostile)


def run_chaos(sc: Scenario, nemesis: Nemesis, seed: int, opts: RunOptions = RunOptions(),
              limits: Limits = Limits(), progress: Progress | None = None) -> dict:
    """Run ``sc`` under ``nemesis`` (target picks seeded by ``seed``); the run's report with ``nemesis``
    (its schedule as fired) and ``check`` (see :func:`hwrom.harness.report.history_report`) added, also
    written to ``<run dir>/report.json``. ``report["ok"]``: every task done and no violation."""
    tick = RunNemesis(nemesis, seed, horizon_s=sc.timeout_s, keys_dir=opts.keys_dir)
    report = run_scenario(sc, opts, progress, tick=tick)
    run_dir = Path(report["run_dir"])
    events = write_merged(run_dir, read_run(run_dir))
    check = history_report(events, limits)
    report["events"] = len(events)
    report["nemesis"] = {"name": nemesis.name, "seed": seed, "fired": tick.driver.log}
    report["check"] = check
    if any(f.action == "forge" for f in nemesis.fault):
        report["hostile"] = tick.hostile.summary()
    report["ok"] = report["result"] == "ok" and check["ok"]
    (run_dir / "report.json").write_text(json.dumps(report, indent=2))
    return report
