"""One society across three hosts, described once: which process runs where, with which arguments.

``docker-compose.yml`` is rendered from this (``python deploy/topology.py > deploy/docker-compose.yml``)
and ``tests/netns`` runs exactly these processes in network namespaces; ``tests/deploy`` checks that
the committed compose file is still what this renders.

Host ``h`` runs router ``router-h`` (listening on 7447, connected to the routers before it);
the world runs on host a; two robots on each host, clients of their own host's router.
"""

from __future__ import annotations

import sys

HOSTS = {"a": "10.77.0.1", "b": "10.77.0.2", "c": "10.77.0.3"}  #: host -> address (network namespaces)
SOCIETY = "demo"
SCENARIO = "visit"  #: built into hwrom; its world and tasks (pursuit takes ~90 s: too long for a test)
PORT = 7447
WORLD_HOST = "a"
ROBOTS = {"a1": "a", "a2": "a", "b1": "b", "b2": "b", "c1": "c", "c2": "c"}  #: robot id -> host
#: the society's first roster, the same on every host (docs/protocol.md): hosts whose routers meet late
#: need a majority of this one list to elect, so two of them never both do
VOTERS = ("a1", "a2", "b1", "b2", "c1")
IMAGE = "hwrom:0.1.0"
ZENOH_IMAGE = "eclipse/zenoh:1.10.2"  #: the router image, same Zenoh release as our eclipse-zenoh wheel
#: where the files live inside every container (compose mounts deploy/zenoh and deploy/hwrom there)
CONTAINER = {"zenoh": "/etc/zenoh", "conf": "/etc/hwrom", "logs": "/var/log/hwrom"}


def router_endpoint(host: str) -> str:
    return f"tcp/router-{host}:{PORT}"


def commands(zenoh_dir: str, conf_dir: str, log_dir: str) -> dict[str, dict]:
    """Each process: ``{"host", "argv"}`` with argv the ``hwrom`` command's arguments.

    ``zenoh_dir`` holds ``deploy/zenoh/*.json5``, ``conf_dir`` the ``deploy/hwrom`` files,
    ``log_dir`` gets each process's events.
    """
    out: dict[str, dict] = {}
    for h in HOSTS:
        out[f"router-{h}"] = {"host": h, "argv": ["router", "--host", "0.0.0.0", "--port", str(PORT),
                                                  "--zenoh-config", f"{zenoh_dir}/router-{h}.json5"]}
    out["world"] = {"host": WORLD_HOST, "argv": [
        "world", "--scenario", SCENARIO, "--society", SOCIETY, "--connect", router_endpoint(WORLD_HOST),
        "--zenoh-config", f"{zenoh_dir}/world.json5", "--log-dir", log_dir]}
    for rid, h in ROBOTS.items():
        out[f"robot-{rid}"] = {"host": h, "argv": [
            "robot", "--id", rid, "--society", SOCIETY, "--connect", router_endpoint(h),
            "--zenoh-config", f"{zenoh_dir}/robot.json5", "--profile", f"{conf_dir}/profile.toml",
            "--norms", f"{conf_dir}/norms.toml", "--log-dir", log_dir, "--voters", ",".join(VOTERS)]}
    return out


def compose() -> dict:
    """The docker-compose document (compose spec; ``docker-compose config`` accepts it)."""
    cmds = commands(CONTAINER["zenoh"], CONTAINER["conf"], CONTAINER["logs"])
    configs = f"./zenoh:{CONTAINER['zenoh']}:ro"
    services: dict[str, dict] = {}
    hosts = list(HOSTS)
    for i, h in enumerate(hosts):
        services[f"router-{h}"] = {
            "image": ZENOH_IMAGE,
            # zenohd takes the same config file that `hwrom router --zenoh-config` takes
            "command": ["-c", f"{CONTAINER['zenoh']}/router-{h}.json5"],
            "volumes": [configs],
            "ports": [f"{PORT + i}:{PORT}"],
            "restart": "always",
            **({"depends_on": [f"router-{x}" for x in hosts[:i]]} if i else {}),
        }
    for name, c in cmds.items():
        if name.startswith("router-"):
            continue
        services[name] = {
            "image": IMAGE, "build": {"context": "..", "dockerfile": "deploy/Dockerfile"},
            "command": c["argv"],
            "volumes": [configs, f"./hwrom:{CONTAINER['conf']}:ro", f"logs:{CONTAINER['logs']}"],
            "depends_on": [f"router-{c['host']}"] + (["world"] if name.startswith("robot-") else []),
            "restart": "on-failure",
        }
    # "version" for Debian's docker-compose 1.29; compose v2 ignores it (with a warning)
    return {"version": "3.8", "services": services, "volumes": {"logs": {}}}


if __name__ == "__main__":
    import yaml

    sys.stdout.write("# Rendered by `python deploy/topology.py > deploy/docker-compose.yml`: edit topology.py.\n"
                     "# Three hosts a, b, c: a Zenoh router each (eclipse/zenoh), the world on a, two robots\n"
                     "# per host as clients of their host's router. See deploy/README.md.\n")
    yaml.safe_dump(compose(), sys.stdout, sort_keys=False, width=120)
