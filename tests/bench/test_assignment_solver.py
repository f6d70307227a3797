"""A robot process needs no numerical library; the solver micro benchmark of ``hwrom bench startup``.

Correctness of the solver against scipy is in ``tests/core/test_assign.py``.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys

from hwrom.bench.startup import callee_times, solver_times

#: A robot's modules, a society forming on the simulated network (calls with several goals closed by
#: every robot's manager), and the velocity controller among walls and neighbours; then what got imported.
ROBOT_WORK = """
import sys
import robot_agent.__main__, robot_agent.agent
from robot_agent.control import Controller
from robot_agent.simnet import SimNet
from schemas import Motion, Neighbour, Sensing, Task

net = SimNet(seed=3)
for i in range(8):
    net.add_robot(f"r{i}", (2.0 * i, 1.0))
net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 32, "y1": 32}))
net.run_until(lambda: net.task_state("area") == "done", 600)
assert net.task_state("area") == "done", net.task_state("area")
s = Sensing(robot="r0", seq=0, t=0.0, x=1.0, y=1.0, rays=(0.5, 6.0, 6.0, 6.0, 6.0, 6.0, 0.8, 0.7), ray_max=6.0,
            neighbours=(Neighbour(id="r1", x=2.0, y=1.5, vx=-0.5, vy=0.0),))
c = Controller(Motion()).command(s, (10.0, 1.0))
print(sorted({m.split(".")[0] for m in sys.modules} & {"numpy", "scipy", "lap", "numba"}))
"""


def test_a_robot_process_imports_no_numerical_library_not_even_once_it_has_worked():
    out = subprocess.run([sys.executable, "-c", ROBOT_WORK], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_solver_benchmark_checks_every_solver_against_scipy_and_keeps_every_sample():
    out = solver_times(shapes=((4, 4), (9, 3)))
    assert set(out["shapes"]) == {"4x4", "9x3"}
    want = {"python", "scipy"} | ({"lap"} if importlib.util.find_spec("lap") else set())
    assert out["lap_installed"] == ("lap" in want)
    for row in out["shapes"].values():
        assert row["agree"] is True
        for name in want:
            assert len(row[f"{name}_samples_ms"]) == 20 and row[f"{name}_ms"] > 0


def test_the_solver_benchmark_notices_a_solver_that_misses_the_optimum(monkeypatch):
    import hwrom.bench.startup

    monkeypatch.setattr(hwrom.bench.startup, "least_total", lambda cost: [(0, 0)])
    out = solver_times(shapes=((6, 6),))
    assert out["shapes"]["6x6"]["agree"] is False


def test_the_callee_benchmark_keeps_every_sample_and_names_a_robot_and_a_margin_per_goal():
    out = callee_times(robots=60, goals=(1, 3), samples=4)
    assert set(out["goals"]) == {"1", "3"}
    for k, row in out["goals"].items():
        assert len(row["samples_ms"]) == 4 and row["ms"] > 0
        assert row["named"] == 1 + 2 * int(k)  # the caller, and per goal its likely winner and the margin (1)
