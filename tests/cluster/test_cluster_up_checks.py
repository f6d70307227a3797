"""What `cluster up` checks before it starts anything (the router's port and address), and the fresh run
directory each `up` gets."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.cluster import new_run_dir, run_dir_for
from hwrom.cli.cluster_file import load_cluster
from hwrom.cli.cmd_cluster import port_problem
from hwrom.cli.main import app

runner = CliRunner()


def _time_wait_port() -> int:
    """A port whose only socket is in TIME-WAIT: the server side closed its connection first. The server
    listens as a Zenoh router does (SO_REUSEADDR, which its TIME-WAIT sockets keep)."""
    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        client = socket.create_connection(("127.0.0.1", port))
        conn, _ = server.accept()
        conn.close()  # the side that closes first keeps the TIME-WAIT, on the server's port
        client.recv(1)
        client.close()
    return port


def test_a_port_with_time_wait_sockets_is_free_as_the_router_sees_it():
    assert port_problem("127.0.0.1", _time_wait_port()) is None


def test_a_listening_port_is_in_use_and_a_foreign_address_is_named():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        assert port_problem("127.0.0.1", busy.getsockname()[1]) == "in use"
    assert port_problem("192.0.2.1", 7447) == "not an address of this machine"  # TEST-NET-1


def _file(tmp_path: Path, hosts: str = "", port: int = 7447) -> Path:
    f = tmp_path / "c.toml"
    # a host beyond loopback needs keys or insecure = true (docs/security.md); these tests are about the address
    top = "insecure = true\n" if hosts else ""
    f.write_text(f'name = "u"\nsociety = "u"\n{top}[router]\nport = {port}\n[robots.scouts]\nreplicas = 1\n{hosts}')
    return f


def test_cluster_up_on_a_busy_port_names_the_field_and_starts_nothing(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        f = _file(tmp_path, port=port)
        r = runner.invoke(app, ["cluster", "up", "-f", str(f), "--runs-dir", str(tmp_path / "runs"), "-d"])
    assert r.exit_code == 2
    assert r.output.strip() == (f"error: {f}: field router.port: 127.0.0.1:{port} is in use (another router?); "
                                "set port = 0 for a free one")
    assert not (tmp_path / "runs").exists()


def test_cluster_up_on_an_address_the_machine_does_not_have_names_the_field(tmp_path):
    f = _file(tmp_path, '[hosts.a]\naddress = "192.0.2.1"\n')
    r = runner.invoke(app, ["cluster", "up", "-f", str(f), "--host", "a", "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 2
    assert r.output.strip() == (f"error: {f}: field hosts.a.address: 192.0.2.1 is not an address of this machine "
                                "(is --host a this one?)")


def test_each_up_gets_a_fresh_run_directory_and_the_link_names_the_latest(tmp_path):
    cf = load_cluster(_file(tmp_path))
    runs = tmp_path / "runs"
    link = run_dir_for(runs, cf, "local")
    link.mkdir(parents=True)  # the one directory every up reused
    (link / "robot.events.jsonl").write_text("{}\n")
    first = new_run_dir(runs, cf, "local")
    (first / "cluster.json").write_text("{}")
    second = new_run_dir(runs, cf, "local")
    assert first != second and not any(second.iterdir())
    assert link.is_symlink() and link.resolve() == second.resolve()
    assert (first / "cluster.json").is_file()  # the last run is kept, apart
    kept = [p for p in runs.iterdir() if p.name.startswith("cluster-u.before-")]
    assert len(kept) == 1 and (kept[0] / "robot.events.jsonl").is_file()


def test_a_replica_has_one_name_its_robot_id(capsys):
    import typer

    from hwrom.cli.cmd_cluster import _target

    state = {"replicas": [{"name": "scouts-3", "service": "scouts", "id": "scouts-3"},
                          {"name": "world", "service": "world"}]}
    assert _target(state, "scouts-3") == "scouts-3"
    assert _target(state, "scouts") == "scouts"
    with pytest.raises(typer.Exit):
        _target(state, "scouts.3")  # the supervisor's old name: an error naming the one form
    said = capsys.readouterr().err.strip()
    assert said == "error: no replica scouts.3: replicas are named by robot id, e.g. scouts-3"
    with pytest.raises(typer.BadParameter, match="no service or replica 'scouts-9'"):
        _target(state, "scouts-9")


def test_the_robot_id_form_is_named_for_any_dotted_replica():
    from hwrom.cli.cluster import no_replica

    assert no_replica("movers.12") == "no replica movers.12: replicas are named by robot id, e.g. movers-12"
    assert no_replica("scouts.x") == "no replica 'scouts.x'"
    assert no_replica("nothing") == "no replica 'nothing'"
