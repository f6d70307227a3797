"""HWROM: a runtime for self-organising robot societies on Zenoh.

This is the package a user imports::

    import hwrom

    sc = hwrom.load_scenario("visit", robots=3)
    with hwrom.LocalSociety(sc) as society:              # a router, the world and 3 robot processes
        society.submit(hwrom.Task(id="t1", kind="visit", params={"x": 4, "y": 4}))
        society.wait(["t1"], timeout_s=60)
        print(society.org())                             # the organisation as it stands
        society.fault("kill", "r03")                     # as `hwrom fault kill r03` would
    print(society.report["tasks_done"])

    report = hwrom.run_scenario(hwrom.load_scenario("sweep"))   # what `hwrom up -s sweep` runs

To talk to a society started elsewhere (``hwrom up``, a cluster): :func:`open_client` with its
endpoint and society. Under this package: ``hwrom.cli`` (the ``hwrom`` command), ``hwrom.harness``
(faults, nemeses, the checker), ``hwrom.bench`` (the benchmarks), ``hwrom.secure`` (keys and a
secured society), ``hwrom.view`` (the browser view and replays). Names are imported on first use, so
``import hwrom`` costs nothing a robot process would not need.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: the public API: name -> the module that defines it
_API = {
    "LocalSociety": "hwrom.cli.run", "RunOptions": "hwrom.cli.run", "RunFailed": "hwrom.cli.run",
    "run_scenario": "hwrom.cli.run",
    "load_scenario": "hwrom.cli.scenario", "ScenarioError": "hwrom.cli.scenario",
    "SocietyClient": "hwrom.cli.client", "TaskTrack": "hwrom.cli.client", "TaskRefused": "hwrom.cli.client",
    "open_client": "hwrom.cli.client",
    "Scenario": "schemas.scenario", "Task": "schemas", "Norms": "schemas", "OrgNode": "schemas",
    "NetConfig": "hwrom_net.transport", "Keys": "hwrom_net.keys",
    "FaultError": "hwrom.harness.faults",
}
_RENAMED = {"load_scenario": "load"}

__all__ = sorted(_API)

if TYPE_CHECKING:
    from hwrom.cli.client import SocietyClient, TaskRefused, TaskTrack, open_client
    from hwrom.cli.run import LocalSociety, RunFailed, RunOptions, run_scenario
    from hwrom.cli.scenario import ScenarioError
    from hwrom.cli.scenario import load as load_scenario
    from hwrom.harness.faults import FaultError
    from hwrom_net.keys import Keys
    from hwrom_net.transport import NetConfig
    from schemas import Norms, OrgNode, Task
    from schemas.scenario import Scenario


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'hwrom' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), _RENAMED.get(name, name))
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
