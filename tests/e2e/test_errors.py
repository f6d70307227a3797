"""A router that is not there, or cannot listen: one line naming what to do and a non-zero exit, never a
traceback; a robot or a world started before its router waits for it (bounded)."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, NetConfig, Transport, free_tcp_port

from ..conftest import wait_until

pytestmark = pytest.mark.processes
runner = CliRunner()
HINT = "start one (`hwrom router`, or `hwrom up`) or point --connect at yours"


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


@pytest.mark.parametrize("argv", [["org"], ["task", "submit", "--id", "t1", "-p", "x=1", "-p", "y=1"]],
                         ids=["org", "task submit"])
def test_a_client_without_a_router_says_what_to_do(argv):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    r = runner.invoke(app, [*argv, "--connect", endpoint])
    assert r.exit_code == 1
    assert _lines(r.output) == [f"error: no router at {endpoint}: {HINT}"]


@pytest.mark.parametrize("component,who", [(["robot", "--id", "r01"], "robot r01"), (["world"], "world")])
def test_a_component_without_a_router_waits_then_says_what_to_do(component, who):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    p = subprocess.run([sys.executable, "-m", "hwrom.cli.main", *component, "--connect", endpoint,
                        "--wait-router-s", "0.5"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 1, p.stderr
    lines = _lines(p.stderr)
    assert f"no router at {endpoint} yet: waiting up to 0.5 s for one" in lines[0]
    assert lines[1:] == [f"error: {who}: no router at {endpoint} after 0.5 s: {HINT}"]


def test_a_robot_started_before_its_router_joins_it_once_it_is_up(spawner):
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    spawner.spawn("r01", "robot_agent", "--id", "r01", "--society", "early", "--connect", endpoint,
                  "--fixed-pose", "0,0", "--wait-router-s", "60")
    assert wait_until(lambda: "waiting up to 60 s" in spawner.log("r01"), 30), spawner.log("r01")
    with EmbeddedRouter(port=port) as router, Transport(NetConfig(connect=(router.endpoint,))) as t:
        assert wait_until(lambda: t.alive_now(Keys("early").alive_all), 30), spawner.log("r01")


def test_router_on_a_busy_port_says_so():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = runner.invoke(app, ["router", "--port", str(port)])
    assert r.exit_code == 1
    assert _lines(r.output) == [f"error: cannot listen on tcp/127.0.0.1:{port}: it is in use (another router?); "
                                "stop that one or pick another --port"]


def test_router_on_an_address_the_machine_does_not_have_says_so():
    r = runner.invoke(app, ["router", "--host", "192.0.2.1", "--port", "7447"])  # TEST-NET-1: never local
    assert r.exit_code == 1
    assert _lines(r.output) == ["error: cannot listen on tcp/192.0.2.1:7447: 192.0.2.1 is not an address of this "
                                "machine; pick one of its own with --host"]
