"""A running cluster: the supervisor loop behind ``hwrom cluster``, and its run directory.

The loop (``python -m hwrom.cli.cluster serve FILE --host H --run-dir D``) runs detached
from the terminal. Everything another terminal needs is in the run directory:

- ``cluster.json``: the state, rewritten atomically each second (supervisor pid, endpoint,
  one row per replica: pid, state, health, role, restarts...);
- ``control.jsonl``: commands appended by ``hwrom cluster scale/stop/start/restart/down`` and
  ``hwrom fault kill/restart/pause/resume`` (one JSON object a line; ``O_APPEND`` writes of a
  line are atomic), read in order;
- ``supervisor.log`` and ``<replica>.log``: what happened, and each process's output.

A replica has one name: ``router``, ``world``, or a robot's id (``scouts-3``, replica 3 of group
``scouts``), in the state, the commands, the logs and the society alike.

Health is read over Zenoh from this loop's own client session: a robot's liveliness token
``hwrom/<society>/alive/<id>`` and its ``stats/<id>`` queryable (healthy once it knows a
society leader), the world's snapshots (healthy while their step advances).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

from .cluster_file import ClusterFile, load_cluster, robot_id
from .supervisor import Spec, Supervisor, same_process

STATE, CONTROL, SUPERVISOR_LOG = "cluster.json", "control.jsonl", "supervisor.log"
TICK_S = 0.2
STATE_EVERY_S = 1.0
HEALTH_MEMBER = "viewer"  #: a secured cluster's health session reads only: the certificate that may write nothing


def run_dir_for(runs_dir: Path, cf: ClusterFile, host: str) -> Path:
    """Where every verb finds the cluster: a link to the run directory of its latest ``up``."""
    suffix = "" if host == "local" else f"-{host}"
    return runs_dir / f"cluster-{cf.name}{suffix}"


def new_run_dir(runs_dir: Path, cf: ClusterFile, host: str) -> Path:
    """A fresh run directory for one ``cluster up`` (``cluster-NAME.<time>``), and the link of
    :func:`run_dir_for` moved to it, so ``hwrom check`` on the link reads this run's history only."""
    link = run_dir_for(runs_dir, cf, host)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    real = link.with_name(f"{link.name}.{stamp}")
    real.mkdir(parents=True)
    if link.is_dir() and not link.is_symlink():  # one directory reused by every up, as runs once were kept
        link.rename(link.with_name(f"{link.name}.before-{stamp}"))
    tmp = link.with_name(f".{link.name}.{stamp}")
    tmp.symlink_to(real.name)
    os.replace(tmp, link)  # atomic: a verb run meanwhile sees the old run or the new one
    return real


def read_state(run_dir: Path) -> dict | None:
    try:
        return json.loads((run_dir / STATE).read_text())
    except (OSError, ValueError):
        return None


def supervisor_alive(state: dict | None):
    """The supervisor's psutil.Process if it still runs, else None."""
    if not state:
        return None
    d = state.get("supervisor", {})
    return same_process(d.get("pid"), d.get("create_time"))


def no_replica(what: str) -> str:
    """Why ``what`` names no replica: one line, naming the robot id form for ``scouts.3``."""
    group, dot, index = what.rpartition(".")
    if dot and group and index.isdigit():
        return f"no replica {what}: replicas are named by robot id, e.g. {robot_id(group, int(index))}"
    return f"no replica {what!r}"


def send(run_dir: Path, op: str, **args: object) -> None:
    """Append one command for the supervisor of ``run_dir``."""
    line = json.dumps({"op": op, **args}) + "\n"
    fd = os.open(run_dir / CONTROL, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line.encode())
    finally:
        os.close(fd)


def role_of(rid: str, leader: str | None, nodes: list) -> str:
    """The robot's place in the organisation, from the org nodes the robots report."""
    if leader == rid:
        return "society leader"
    mine = [n for n in nodes if n.leader == rid and n.level >= 1]
    if any(n.children for n in mine):
        return "team leader"
    if any(n.id_ros.startswith("ros-") for n in mine):
        return "member (holds " + ",".join(g for n in mine for g in n.goals)[:24] + ")"
    return "member" if leader else "-"


def host_keys(cf: ClusterFile, host: str, run_dir: Path):
    """(the keys of ``host``'s processes, its router's member) for a secured cluster (``docs/security.md``):
    the file's keystore, or throwaway keys made in ``run_dir`` (one host only). Only this host's members
    are checked: another host's private keys need not be here. Its router presents ``router-<host>``
    where the keystore has that router certificate, else ``router``.

    Raises:
        KeystoreError: another society's keystore, or a member of this host missing, revoked or expired.
    """
    from hwrom.secure.keystore import Keystore
    from hwrom.secure.run import SecureRun

    here = [robot_id(g, i) for g, grp in cf.robots.items() for i in range(1, grp.replicas + 1)
            if cf.robot_host(g, i) == host]
    keys = Path(cf.keys) if cf.keys is not None else None
    router = "router"
    if keys is not None and Keystore.open(keys).roster().class_of(f"router-{host}") == "router":
        router = f"router-{host}"
    world_here = cf.world.enabled and cf.host_of(cf.world) == host
    members = (router, HEALTH_MEMBER, *(("world",) if world_here else ()))
    return SecureRun.prepare(run_dir, cf.society, here, keys, members=members), router


class Cluster:
    """Builds the replicas of one host of a cluster file and keeps them as asked."""

    def __init__(self, cf: ClusterFile, host: str, run_dir: Path, port: int | None = None) -> None:
        from hwrom_net.transport import free_tcp_port

        from .run import RunOptions
        from .scenario import load

        self.cf, self.host, self.run_dir = cf, host, run_dir
        addr = cf.hosts[host].address if host in cf.hosts else "127.0.0.1"
        self.port = port or cf.router.port or free_tcp_port(addr)
        self.address = addr
        self.endpoint = cf.endpoint(host, self.port)
        self.sc = load(cf.scenario, society=cf.society, **({"seed": cf.world.seed} if cf.world.seed is not None else {}))
        self.opts = RunOptions(runs_dir=run_dir.parent, lease_ms=cf.lease_ms)
        self.secure, self.router_member = host_keys(cf, host, run_dir) if cf.secured else (None, "router")
        self.sup = Supervisor(run_dir, new_session=True)
        self.scale: dict[str, int] = {g: grp.replicas for g, grp in cf.robots.items()}
        self.stop_event = threading.Event()
        self._control_offset = 0
        self._log = open(run_dir / SUPERVISOR_LOG, "a", buffering=1)

    def say(self, line: str) -> None:
        self._log.write(f"{time.strftime('%H:%M:%S')} {line}\n")

    # --- specs --------------------------------------------------------------------
    def _common(self, svc) -> dict:
        return dict(env=dict(svc.env), restart=svc.policy(), backoff=svc.backoff.build(),
                    health=svc.healthcheck.build(), depends_on=dict(svc.depends_on))

    def _router_config(self) -> str | None:
        """A Zenoh config file connecting this host's router to the other hosts' routers."""
        if self.cf.router.zenoh_config:  # the user's file names the peers itself (deploy/zenoh/router-*.json5)
            return self.cf.router.zenoh_config
        others = [self.cf.endpoint(h) for h in self.cf.host_names() if h != self.host]
        if not others:
            return None
        path = self.run_dir / "router.json5"
        cfg = {"mode": "router", "connect": {"endpoints": others}, "scouting": {"multicast": {"enabled": False}}}
        path.write_text(json.dumps(cfg, indent=2) + "\n")
        return str(path)

    def add_router(self) -> None:
        args = ["hwrom.cli.main", "router", "--host", self.address, "--port", str(self.port),
                "--lease-ms", str(self.cf.lease_ms)]
        if self.secure is not None:
            args += ["--keys", str(self.secure.store.root), "--as", self.router_member]
        cfg = self._router_config()
        if cfg:
            args += ["--zenoh-config", cfg]
        self.sup.add(Spec("router", args, **self._common(self.cf.router)))

    def add_world(self) -> None:
        from .run import world_args

        w = self.cf.world
        if not w.enabled or self.cf.host_of(w) != self.host:
            return
        args = world_args(self.sc, self.endpoint, self.run_dir, self.opts, self.secure)
        if w.zenoh_config:
            args += ["--zenoh-config", w.zenoh_config]
        self.sup.add(Spec("world", args, **self._common(w)))

    def add_robot(self, group: str, index: int) -> None:
        from .run import robot_args

        grp = self.cf.robots[group]
        if self.cf.robot_host(group, index) != self.host:
            return
        rid = robot_id(group, index)
        pose = None if self.cf.world.enabled else (float(index), float(list(self.cf.robots).index(group)))
        # every host derives the same first roster from the file: its groups' first replicas, in order
        voters = [robot_id(g, i) for g, gr in self.cf.robots.items() for i in range(1, gr.replicas + 1)]
        if self.secure is not None and not self.secure.ident(rid).cert.is_file():
            self.say(f"{rid}: not in the keystore {self.secure.store.root}: not started (hwrom keys add {rid}, "
                     f"then restart the router: its access control is fixed at start)")
            return
        args = robot_args(rid, self.sc, self.endpoint, self.run_dir, self.opts, pose, grp.profile, voters,
                          secure=self.secure)
        if grp.zenoh_config:
            args += ["--zenoh-config", grp.zenoh_config]
        spec = Spec(rid, args, service=group, **self._common(grp))
        # a dependency on a service that runs on another host is that host's business
        spec.depends_on = {s: c for s, c in spec.depends_on.items() if self._here(s)}
        self.sup.add(spec)

    def _here(self, service: str) -> bool:
        if service == "router":
            return True
        if service == "world":
            return self.cf.world.enabled and self.cf.host_of(self.cf.world) == self.host
        if service in self.cf.robots:  # a group counts here when one of its replicas is placed here
            return any(self.cf.robot_host(service, i) == self.host for i in range(1, self.scale[service] + 1))
        return False

    def build(self) -> None:
        self.add_router()
        self.add_world()
        for g, n in self.scale.items():
            for i in range(1, n + 1):
                self.add_robot(g, i)

    # --- control --------------------------------------------------------------------
    def targets(self, what: str) -> list[str]:
        """Replica names of a service (``scouts``) or of one replica (``scouts-3``)."""
        if what in self.sup.replicas:
            return [what]
        return [n for n, r in self.sup.replicas.items() if r.spec.service == what]

    def apply(self, cmd: dict) -> None:
        op = cmd.get("op")
        if op == "down":
            self.say("down requested")
            self.stop_event.set()
        elif op == "scale":
            g, n = cmd.get("group"), int(cmd.get("n", 0))
            if g not in self.cf.robots:
                self.say(f"scale: unknown group {g!r}")
                return
            old = self.scale[g]
            self.scale[g] = n
            for i in range(old + 1, n + 1):
                self.add_robot(g, i)
            for i in range(old, n, -1):
                self.sup.remove(robot_id(g, i))
            self.say(f"scale {g}: {old} -> {n}")
        elif op in ("stop", "start", "restart", "pause", "resume", "kill"):
            names = self.targets(str(cmd.get("target")))
            for name in names:
                getattr(self.sup, op)(name)
                self.say(f"{op} {name}")
            if not names:
                self.say(f"{op}: {no_replica(str(cmd.get('target')))}")
        else:
            self.say(f"unknown command {cmd!r}")

    def read_control(self) -> None:
        path = self.run_dir / CONTROL
        try:
            with open(path, "rb") as fh:
                fh.seek(self._control_offset)
                data = fh.read()
        except FileNotFoundError:
            return
        end = data.rfind(b"\n") + 1  # a line still being written waits for the next read
        self._control_offset += end
        for line in data[:end].splitlines():
            try:
                self.apply(json.loads(line))
            except (ValueError, TypeError, KeyError) as exc:
                self.say(f"bad command {line[:80]!r}: {exc}")

    # --- health -----------------------------------------------------------------------
    @staticmethod
    def drain(client, most: int = 5000) -> None:
        """Handle everything the client received (``pump(0)`` takes one message; task status can flood)."""
        for _ in range(most):
            if client.t.inbox.empty():
                break
            client.pump(0.0)
        # a cluster lives long: keep none of the history a run's client keeps for its report
        client.statuses.clear()
        client.world_events.clear()
        client.discovered.clear()

    def probe(self, client, seen: dict) -> None:
        """Read every replica's health once, over Zenoh; report it to the supervisor."""
        self.drain(client)
        alive = set(client.alive_robots())
        stats = client.stats(timeout_s=0.5)
        nodes = client.org_nodes(timeout_s=0.5)
        for name, rep in list(self.sup.replicas.items()):
            if rep.spec.service == "world":
                # healthy while snapshots keep coming: one arrived since the previous probe
                snap = client.snapshot
                ok = snap is not None and snap is not seen.get("snapshot")
                seen["snapshot"] = snap
                step = snap.step if snap is not None else -1
                self.sup.report_health(name, ok, {"role": f"world step {step}" if step >= 0 else "-"})
            elif rep.spec.service in self.cf.robots:
                rid = name
                st = stats.get(rid, {})
                leader = st.get("leader")
                ok = rid in alive and leader is not None
                self.sup.report_health(name, ok, {"id": rid, "leader": leader, "term": st.get("term", 0),
                                                  "role": role_of(rid, leader, nodes) if rid in alive else "-"})

    def router_listens(self) -> bool:
        """The router's health: its port accepts a TCP connection (within 0.2 s). A secured router's is read
        from the kernel's table of listening sockets instead: a connection without a TLS handshake stalls
        its accepts about 100 ms (ZENOH_NOTES), and a probe every 0.2 s would slow every join."""
        import socket

        if self.secure is not None:
            import psutil

            return any(c.status == psutil.CONN_LISTEN and c.laddr and c.laddr.port == self.port
                       for c in psutil.net_connections(kind="tcp"))
        try:
            with socket.create_connection((self.address, self.port), timeout=0.2):
                return True
        except OSError:
            return False

    # --- state ---------------------------------------------------------------------------
    def _order(self, rep) -> tuple[int, int]:
        """router, world, then the groups in the file's order, replicas by number."""
        services = ["router", "world", *self.cf.robots]
        idx = rep.name.rsplit("-", 1)[1] if rep.spec.service in self.cf.robots else "0"
        return services.index(rep.spec.service), int(idx)

    def write_state(self, status: str) -> None:
        import psutil

        me = psutil.Process()
        state = {"name": self.cf.name, "host": self.host, "society": self.cf.society, "endpoint": self.endpoint,
                 "status": status, "updated_at": time.time(), "scale": self.scale,
                 "supervisor": {"pid": me.pid, "create_time": me.create_time()},
                 "replicas": [{**r.row(), **({"id": r.name} if r.spec.service in self.cf.robots else {})}
                              for r in sorted(self.sup.replicas.values(), key=self._order)]}
        tmp = self.run_dir / (STATE + ".tmp")
        tmp.write_text(json.dumps(state, indent=1))
        os.replace(tmp, self.run_dir / STATE)

    def serve(self) -> int:
        """Run until ``down`` (or SIGTERM/SIGINT); stops every replica before returning."""
        from hwrom_net.keys import Keys
        from hwrom_net.transport import NetConfig, Transport, install_stop_handlers

        from .client import SocietyClient

        install_stop_handlers(self.stop_event.set)
        self.build()
        self.say(f"up: cluster {self.cf.name} host {self.host}, router {self.endpoint}, run dir {self.run_dir}")
        transport = client = None
        last_state = last_probe = last_router = 0.0
        router_every = self.cf.router.healthcheck.interval_s
        seen: dict = {}  #: the last world snapshot a probe saw
        interval = min([s.health.interval_s for s in (r.spec for r in self.sup.replicas.values()) if s.health]
                       or [1.0])
        try:
            self.write_state("starting")
            while not self.stop_event.is_set():
                self.read_control()
                for line in self.sup.tick():
                    self.say(line)
                now = time.monotonic()
                router = self.sup.replicas.get("router")
                if router is not None and router.alive() and now - last_router >= router_every:
                    last_router = now
                    self.sup.report_health("router", self.router_listens())
                if client is None and router is not None and router.alive() and router.health in ("healthy", "-"):
                    try:  # our own window on the society, once its router listens
                        net = self.secure.client_net(self.endpoint, self.cf.lease_ms, HEALTH_MEMBER) \
                            if self.secure is not None else NetConfig(connect=(self.endpoint,), lease_ms=self.cf.lease_ms)
                        transport = Transport(net)
                        client = SocietyClient(transport, Keys(self.cf.society), f"cluster-{self.cf.name}-{self.host}")
                    except Exception as exc:  # the router is not listening yet: try again later
                        self.say(f"health session not open yet: {exc}")
                        if transport is not None:
                            transport.close()
                        transport = client = None
                if client is not None and now - last_probe >= interval:
                    last_probe = now
                    self.probe(client, seen)
                elif client is not None:
                    self.drain(client)
                if now - last_state >= STATE_EVERY_S:
                    last_state = now
                    self.write_state("running")
                self.stop_event.wait(TICK_S)
        finally:
            self.write_state("stopping")
            codes = self.sup.stop_all(order=["world", "router"])
            self.say("down: exit codes " + json.dumps(codes))
            if transport is not None:
                transport.close()
            self.write_state("down")
            self._log.close()
        return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hwrom.cli.cluster")
    p.add_argument("command", choices=["serve"])
    p.add_argument("file", type=Path)
    p.add_argument("--host", default=None)
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--port", type=int, default=None)
    a = p.parse_args(argv)
    cf = load_cluster(a.file)
    a.run_dir.mkdir(parents=True, exist_ok=True)
    return Cluster(cf, a.host or cf.host_names()[0], a.run_dir, a.port).serve()


if __name__ == "__main__":
    sys.exit(main())
