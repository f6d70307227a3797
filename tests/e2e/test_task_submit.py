"""`hwrom task submit` and `hwrom org` against a running society of robot processes."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from hwrom.cli.main import app

from ..conftest import wait_until

pytestmark = pytest.mark.processes
runner = CliRunner()


def test_submit_is_accepted_done_and_visible_in_org(spawner, router, tmp_path):
    for i, rid in enumerate(["r1", "r2", "r3"]):
        spawner.spawn(rid, "robot_agent", "--id", rid, "--society", "cli", "--connect", router.endpoint,
                      "--fixed-pose", f"{i},0", "--log-dir", str(tmp_path))
    common = ["--society", "cli", "--connect", router.endpoint]
    result = None

    def submitted() -> bool:
        nonlocal result
        result = runner.invoke(app, ["task", "submit", "--id", "job1", "--kind", "visit", "-p", "x=4", "-p", "y=2",
                                     "--wait", "--timeout-s", "5", *common])
        return result.exit_code == 0

    assert wait_until(submitted, 60, poll_s=0.5), result.output
    assert json.loads(result.stdout.strip().splitlines()[-1])["state"] == "done"
    org = runner.invoke(app, ["org", "--json", *common])
    assert org.exit_code == 0, org.output
    tree = json.loads(org.stdout)
    assert tree["levels"] == 2 and tree["robots"] == 3
    assert "job1" in tree["tree"]["goals"]


def test_submit_without_a_society_fails_clearly(router):
    r = runner.invoke(app, ["task", "submit", "--id", "lonely", "-p", "x=1", "-p", "y=1", "--timeout-s", "1",
                            "--society", "nobody", "--connect", router.endpoint])
    assert r.exit_code == 1
    assert "no society leader answered" in r.output


def test_a_long_valid_task_id_gets_an_answer_not_a_traceback(router):
    long_id = "t" * 100  # a valid task id (up to 128 characters) once broke the client's own inbox key
    r = runner.invoke(app, ["task", "submit", "--id", long_id, "-p", "x=1", "-p", "y=1", "--timeout-s", "0.5",
                            "--society", "nobody", "--connect", router.endpoint])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert r.output.strip().splitlines() == [f"error: task {long_id} was not accepted within 0.5 s: no society "
                                             "leader answered"]


def test_submit_with_bad_params_names_the_field(router):
    r = runner.invoke(app, ["task", "submit", "--id", "bad", "-p", "x=1", "--connect", router.endpoint])
    assert r.exit_code == 2 and "params.y" in r.output
