"""deploy/: the compose file, the Dockerfile and the Zenoh configs describe the processes the
network-namespace test runs (tests/netns), with the same arguments and config files."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
import yaml

from hwrom.cli.cluster_file import load_cluster
from hwrom.cli.scenario import load
from hwrom_net.transport import NetConfig
from schemas import Norms, Profile

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def topology():
    spec = importlib.util.spec_from_file_location("topology", DEPLOY / "topology.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


topo = topology()
compose = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())


def mounts(service: dict) -> dict[str, Path]:
    """Container directory -> the deploy/ directory mounted there."""
    out = {}
    for v in service.get("volumes", []):
        src, dst = v.split(":")[:2]
        if src.startswith("./"):
            out[dst] = DEPLOY / src[2:]
    return out


def to_host(arg: str, service: dict) -> str:
    for dst, src in mounts(service).items():
        if arg.startswith(dst + "/"):
            return str(src) + arg[len(dst):]
    return arg


def test_compose_file_is_what_the_topology_renders():
    assert compose == topo.compose(), "run: python deploy/topology.py > deploy/docker-compose.yml"


def test_services_are_the_netns_processes_with_the_same_arguments():
    ran = topo.commands(str(DEPLOY / "zenoh"), str(DEPLOY / "hwrom"), "/var/log/hwrom")
    services = compose["services"]
    assert set(services) == set(ran)
    for name, c in ran.items():
        svc = services[name]
        if name.startswith("router-"):
            # compose runs zenohd; the netns test runs `hwrom router` on the same config file and port
            assert svc["image"].startswith("eclipse/zenoh:")
            cfg = to_host(svc["command"][svc["command"].index("-c") + 1], svc)
            assert cfg == c["argv"][c["argv"].index("--zenoh-config") + 1] and Path(cfg).is_file()
            assert c["argv"][c["argv"].index("--port") + 1] == str(topo.PORT)
            assert svc["ports"][0].endswith(f":{topo.PORT}")
        else:
            assert svc["image"] == topo.IMAGE and svc["build"]["dockerfile"] == "deploy/Dockerfile"
            assert [to_host(a, svc) for a in svc["command"]] == c["argv"]
            assert f"router-{c['host']}" in svc["depends_on"]
            for a in svc["command"]:  # every file named in a command is mounted from deploy/
                if a.startswith("/etc/"):
                    assert Path(to_host(a, svc)).is_file(), (name, a)


class Zcfg:
    """A Zenoh JSON5 file as Zenoh itself reads it (so a file Zenoh refuses fails here)."""

    def __init__(self, name: str) -> None:
        self.cfg = NetConfig(config_file=str(DEPLOY / "zenoh" / name), override=False).to_zenoh()

    def get_json(self, key: str):
        return json.loads(self.cfg.get_json(key))


def test_zenoh_configs_explicit_endpoints_no_multicast():
    hosts = list(topo.HOSTS)
    for i, h in enumerate(hosts):
        cfg = Zcfg(f"router-{h}.json5")
        assert cfg.get_json("mode") == "router"
        assert cfg.get_json("scouting/multicast/enabled") is False
        assert cfg.get_json("listen/endpoints") == [f"tcp/0.0.0.0:{topo.PORT}"]
        # each router connects to every router before it: one link per pair, a full mesh
        assert cfg.get_json("connect/endpoints") == [topo.router_endpoint(x) for x in hosts[:i]]
    for client in ("world", "robot"):
        cfg = Zcfg(f"{client}.json5")
        assert cfg.get_json("mode") == "client" and cfg.get_json("scouting/multicast/enabled") is False
        assert cfg.get_json("transport/link/tx/lease") == 1000
    for f in (DEPLOY / "zenoh").glob("*.json5"):
        assert "tls:" in f.read_text(), f"{f.name}: TLS settings to uncomment"


def test_dockerfile_builds_the_hwrom_image():
    lines = [ln.split() for ln in (DEPLOY / "Dockerfile").read_text().splitlines() if ln and not ln.startswith("#")]
    froms = [ln[1] for ln in lines if ln[0] == "FROM"]
    assert froms and froms[0].startswith("python:3.11")
    copied = {ln[1].rstrip("/"): ln[2].rstrip("/") for ln in lines if ln[0] == "COPY" and len(ln) == 3}
    pkgs = tomllib.loads((DEPLOY.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    for pkg in pkgs:
        assert pkg.rstrip("*") in copied, pkg
    # the image carries the same files compose mounts, at the same places
    svc = compose["services"]["world"]
    for dst, src in mounts(svc).items():
        assert copied.get(f"deploy/{src.name}") == dst
    assert ["ENTRYPOINT", '["hwrom"]'] in lines


def test_robot_profile_and_norms_are_the_scenarios():
    sc = load(topo.SCENARIO)
    assert Profile.model_validate(tomllib.loads((DEPLOY / "hwrom" / "profile.toml").read_text())) == sc.profile
    assert Norms.model_validate(tomllib.loads((DEPLOY / "hwrom" / "norms.toml").read_text())) == sc.norms


def test_multi_host_cluster_file_places_every_host():
    cf = load_cluster(DEPLOY / "cluster-hosts.toml")
    assert cf.host_names() == list(topo.HOSTS)
    assert {cf.endpoint(h) for h in cf.host_names()} == {f"tcp/{a}:{topo.PORT}" for a in topo.HOSTS.values()}
    placed = {cf.robot_host("scouts", i) for i in range(1, cf.robots["scouts"].replicas + 1)}
    assert placed == set(topo.HOSTS) and cf.host_of(cf.world) == topo.WORLD_HOST


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="docker-compose is not installed")
def test_docker_compose_accepts_the_file():
    r = subprocess.run(["docker-compose", "-f", str(DEPLOY / "docker-compose.yml"), "config", "-q"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
