"""The cluster file: what validates, and the one-line errors naming the field (nothing starts)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.cluster_file import ClusterFileError, load_cluster, robot_id
from hwrom.cli.main import app

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()

GOOD = """
name = "t"
society = "t"
[world]
restart = "on-failure:3"
[robots.scouts]
replicas = 2
restart = "always"
depends_on = { router = "started", world = "healthy" }
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_the_shipped_cluster_files_validate():
    for f in (ROOT / "deploy").glob("*.toml"):
        cf = load_cluster(f)
        assert cf.robots, f


def test_a_good_file_and_its_defaults(tmp_path):
    cf = load_cluster(write(tmp_path, GOOD))
    assert cf.router.policy().mode == "always" and cf.world.policy().max_retries == 3
    assert cf.robots["scouts"].healthcheck.build() is not None and cf.router.healthcheck.build() is not None
    assert cf.world.depends_on == {"router": "healthy"}
    assert cf.host_names() == ["local"] and cf.endpoint("local") == "tcp/127.0.0.1:7447"
    assert robot_id("scouts", 2) == "scouts-2"


@pytest.mark.parametrize("change, field", [
    ('[robots.scouts]\nrestart = "sometimes"', "robots.scouts.restart"),
    ('[robots.scouts]\ndepends_on = { nowhere = "started" }', "robots.scouts.depends_on"),
    ('[robots.scouts]\ndepends_on = { router = "ready" }', "robots.scouts.depends_on.router"),
    ('[robots.world]\nreplicas = 1', "robots"),
    ('[robots.scouts-1]\nreplicas = 1', "robots"),  # its name would be group scouts's first replica's
    ('[robots.scouts]\nreplicas = -1', "robots.scouts.replicas"),
    ('[robots.scouts]\nreplicas = 1\nlegs = 4', "robots.scouts.legs"),
    ('[robots.scouts]\nprofile = { capability = { organisation = 2 } }', "robots.scouts.profile.capability.organisation"),
    ('[robots.scouts]\nhost = "mars"', "robots.scouts.host"),
    ('[world]\nenabled = false\n[robots.scouts]\ndepends_on = { world = "healthy" }', "robots.scouts.depends_on"),
    ('[robots.scouts]\nhealthcheck = { interval_s = 0 }', "robots.scouts.healthcheck.interval_s"),
])
def test_bad_fields_are_named_in_one_line(tmp_path, change, field):
    with pytest.raises(ClusterFileError) as exc:
        load_cluster(write(tmp_path, 'name = "t"\n' + change + "\n"))
    msg = str(exc.value)
    assert "\n" not in msg and f"field {field}" in msg, msg


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ClusterFileError, match="cannot read"):
        load_cluster(tmp_path / "none.toml")
    with pytest.raises(ClusterFileError, match="not valid TOML"):
        load_cluster(write(tmp_path, "name = "))
    with pytest.raises(ClusterFileError, match="field robots"):
        load_cluster(write(tmp_path, 'name = "t"\n'))


def test_up_with_a_bad_file_starts_nothing(tmp_path):
    f = write(tmp_path, 'name = "t"\n[robots.scouts]\nrestart = "sometimes"\n')
    r = runner.invoke(app, ["cluster", "up", "-f", str(f), "-d", "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 2 and "field robots.scouts.restart" in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists()


def test_verbs_on_a_cluster_that_is_not_running_say_so(tmp_path):
    f = write(tmp_path, GOOD)
    for verb in (["ps"], ["stop", "scouts"], ["scale", "scouts=3"]):
        r = runner.invoke(app, ["cluster", *verb, "-f", str(f), "--runs-dir", str(tmp_path)])
        assert r.exit_code == 1 and "is not running" in r.output, (verb, r.output)
    r = runner.invoke(app, ["cluster", "scale", "nobody=3", "-f", str(f), "--runs-dir", str(tmp_path)])
    assert r.exit_code == 2 and "not a robot group" in r.output


def test_up_refuses_a_router_port_in_use(tmp_path):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        f = write(tmp_path, GOOD + f"[router]\nport = {port}\n")
        r = runner.invoke(app, ["cluster", "up", "-f", str(f), "-d", "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 2 and "field router.port" in r.output and "in use" in r.output
    assert not (tmp_path / "runs").exists()
