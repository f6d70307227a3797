"""The cluster file (TOML): a society described once, as compose describes services.

```toml
name = "demo"              # the run directory is <runs-dir>/cluster-<name>[-<host>]
society = "demo"
scenario = "visit"         # the world, norms and capture settings of the robots

[router]                   # one per host
port = 7447                # 0: a free port, kept across restarts
restart = "always"

[world]
restart = "on-failure:3"
depends_on = { router = "healthy" }

[robots.scouts]            # a robot group: replicas scouts-1 ... (each named by its robot id)
replicas = 4
profile = { capability = { max_speed = 1.2 } }
restart = "on-failure"
backoff = { initial_s = 0.5, max_s = 10 }
healthcheck = { interval_s = 1, retries = 3, start_period_s = 20 }
depends_on = { router = "healthy", world = "healthy" }

[hosts.a]                  # optional: several hosts, one router each, routers connected
address = "10.0.0.1"
```

Secured (``docs/security.md``): ``keys = "DIR"`` (a keystore, relative to the file) or ``secure = true``
(on loopback only: throwaway keys in the run directory) runs every link over mutual TLS with the
society's access control and signed messages. A file whose hosts are not all loopback must say one
of them, or ``insecure = true``: it is refused otherwise.

A robot is healthy when its liveliness token is up and it knows a society leader
(its ``stats`` queryable names one); the world when its snapshots keep coming; the router
when its port accepts TCP connections.
"""

from __future__ import annotations

import ipaddress
import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from hwrom_net.keys import check_ident
from schemas import Profile

from . import tomlfile
from .supervisor import Backoff, HealthCheck, RestartPolicy

Condition = Literal["started", "healthy"]
RESERVED = ("router", "world")


class ClusterFileError(ValueError):
    """One line naming the file and the field."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BackoffSpec(_Strict):
    initial_s: float = Field(0.5, gt=0, le=600)
    factor: float = Field(2.0, ge=1, le=10)
    max_s: float = Field(10.0, gt=0, le=3600)
    reset_after_s: float = Field(10.0, gt=0, le=3600)

    def build(self) -> Backoff:
        return Backoff(self.initial_s, self.factor, self.max_s, self.reset_after_s)


class HealthSpec(_Strict):
    disable: bool = False
    interval_s: float = Field(1.0, ge=0.2, le=60)
    retries: int = Field(3, ge=1, le=100)
    start_period_s: float = Field(20.0, ge=0, le=600)

    def build(self) -> HealthCheck | None:
        return None if self.disable else HealthCheck(self.interval_s, self.retries, self.start_period_s)


class ServiceSpec(_Strict):
    restart: str = "no"
    backoff: BackoffSpec = BackoffSpec()
    healthcheck: HealthSpec = HealthSpec()
    depends_on: dict[str, Condition] = {}
    env: dict[str, str] = {}
    host: str | None = None  #: which host of ``[hosts]`` runs it (default: the first)
    zenoh_config: str | None = None  #: a Zenoh JSON5 file for this service (TLS, auth, ...)

    @field_validator("restart")
    @classmethod
    def _policy(cls, v: str) -> str:
        RestartPolicy.parse(v)
        return v

    def policy(self) -> RestartPolicy:
        return RestartPolicy.parse(self.restart)


class RouterSpec(ServiceSpec):
    restart: str = "always"
    port: int = Field(7447, ge=0, le=65535)  #: 0: pick a free port at ``up``
    #: healthy once its port accepts TCP connections
    healthcheck: HealthSpec = HealthSpec(interval_s=0.2, retries=10, start_period_s=5)


class WorldSpec(ServiceSpec):
    enabled: bool = True  #: False: robots hold fixed poses and finish tasks at once
    seed: int | None = None
    depends_on: dict[str, Condition] = {"router": "healthy"}


class RobotGroup(ServiceSpec):
    replicas: int = Field(1, ge=0, le=500)
    profile: Profile = Profile()
    depends_on: dict[str, Condition] = {"router": "healthy"}
    #: several hosts: replica i goes to hosts[(i-1) % len(hosts)] when ``host`` is not set
    spread: list[str] = []


class HostSpec(_Strict):
    address: str = "127.0.0.1"
    port: int | None = Field(None, ge=1, le=65535)  #: default: the router's port


class ClusterFile(_Strict):
    name: str
    society: str = "default"
    scenario: str = "visit"
    lease_ms: int = Field(1000, ge=100, le=600_000)
    router: RouterSpec = RouterSpec()
    world: WorldSpec = WorldSpec()
    robots: dict[str, RobotGroup] = Field(min_length=1)
    hosts: dict[str, HostSpec] = {}
    secure: bool = False  #: mutual TLS, access control and signed messages on every link; implied by ``keys``
    keys: str | None = None  #: a keystore directory (``hwrom keys init``), relative to the file
    insecure: bool = False  #: hosts beyond loopback with no keys: only on a network you trust

    @property
    def secured(self) -> bool:
        return self.secure or self.keys is not None

    @field_validator("name", "society")
    @classmethod
    def _ident(cls, v: str) -> str:
        return check_ident(v, "name")

    @field_validator("robots")
    @classmethod
    def _groups(cls, v: dict[str, RobotGroup]) -> dict[str, RobotGroup]:
        for g in v:
            check_ident(g, "robot group")
            if g in RESERVED or "." in g:
                raise ValueError(f"robot group {g!r}: must not be router or world, nor contain '.'")
            if re.search(r"-\d+$", g):  # its name would be another group's replica's (scouts-1 of scouts)
                raise ValueError(f"robot group {g!r}: must not end in -N (replicas are named GROUP-N)")
        return v

    @model_validator(mode="after")
    def _references(self) -> "ClusterFile":
        services = {"router", "world", *self.robots}
        hosts = set(self.hosts) or {"local"}
        named = [("router", self.router), ("world", self.world), *((f"robots.{g}", s) for g, s in self.robots.items())]
        for where, svc in named:
            for dep in svc.depends_on:
                if dep not in services or dep == where.split(".")[-1]:
                    raise ValueError(f"{where}.depends_on: unknown service {dep!r} (services: {', '.join(sorted(services))})")
                if dep == "world" and not self.world.enabled:
                    raise ValueError(f"{where}.depends_on: world is disabled (world.enabled = false)")
            if svc.host is not None and svc.host not in hosts:
                raise ValueError(f"{where}.host: unknown host {svc.host!r} (hosts: {', '.join(sorted(hosts))})")
        for g, grp in self.robots.items():
            for h in grp.spread:
                if h not in hosts:
                    raise ValueError(f"robots.{g}.spread: unknown host {h!r} (hosts: {', '.join(sorted(hosts))})")
        for g, grp in self.robots.items():  # a group depending on a group would start in a cycle or never
            for dep in grp.depends_on:
                if dep in self.robots and g in self.robots[dep].depends_on:
                    raise ValueError(f"robots.{g}.depends_on: {g} and {dep} depend on each other")
        return self._security()

    def _security(self) -> "ClusterFile":
        if self.insecure and self.secured:
            raise ValueError(f"insecure: contradicts {'keys' if self.keys is not None else 'secure'} (a secured "
                             f"file cannot be insecure too): drop one")
        remote = [(h, s.address) for h, s in self.hosts.items() if not is_loopback(s.address)]
        if remote and not self.secured and not self.insecure:
            h, addr = remote[0]
            raise ValueError(f"hosts.{h}.address: {addr} is not loopback, and anyone who reaches a router could "
                             f"join: give keys = \"DIR\" (hwrom keys init), or insecure = true on a network you trust")
        if remote and self.secure and self.keys is None:
            h, addr = remote[0]
            raise ValueError(f"keys: secure = true across hosts ({h} at {addr}) needs keys = \"DIR\": throwaway "
                             f"keys serve one host only")
        return self

    # --- placement -----------------------------------------------------------------
    def host_names(self) -> list[str]:
        return list(self.hosts) or ["local"]

    def host_of(self, svc: ServiceSpec) -> str:
        return svc.host or self.host_names()[0]

    def robot_host(self, group: str, index: int) -> str:
        """Host of replica ``index`` (1-based) of ``group``."""
        grp = self.robots[group]
        if grp.host is None and grp.spread:
            return grp.spread[(index - 1) % len(grp.spread)]
        return self.host_of(grp)

    def endpoint(self, host: str, port: int | None = None) -> str:
        """The Zenoh endpoint of ``host``'s router."""
        h = self.hosts.get(host, HostSpec())
        return f"{'tls' if self.secured else 'tcp'}/{h.address}:{h.port or port or self.router.port}"


def is_loopback(address: str) -> bool:
    """``127.0.0.0/8``, ``::1`` or ``localhost``; a name other than localhost is not (it may resolve anywhere)."""
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address.strip("[]")).is_loopback
    except ValueError:
        return False


def robot_id(group: str, index: int) -> str:
    """Stable across restarts: replica 2 of group scouts is always robot ``scouts-2``."""
    return f"{group}-{index}"


def load_cluster(path: Path) -> ClusterFile:
    """Read and validate a cluster file.

    Raises:
        ClusterFileError: missing file, bad TOML, or the first field that does not validate.
    """
    path = Path(path)
    cf = tomlfile.validate(path, tomlfile.read(path, ClusterFileError), ClusterFile, ClusterFileError)
    if cf.keys is not None and not Path(cf.keys).is_absolute():
        cf = cf.model_copy(update={"keys": str((path.parent / cf.keys).resolve())})
    return cf
