"""Separate network hosts on this machine: one network namespace per host, joined by veth pairs
to a bridge in a "switch" namespace, each host resolving ``router-<h>`` through its own
``/etc/netns/<ns>/hosts`` (``ip netns exec`` mounts it over ``/etc/hosts``), as compose's DNS would.

Everything is named with this process's pid, so parallel runs never meet, and removed at exit.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path


def skip_reason() -> str | None:
    """Why network namespaces cannot be made here (None: they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "no `ip` program (iproute2)"
    probe = f"hwprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot make a network namespace: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def ip(*args: str, ns: str | None = None) -> None:
    """Run ``ip`` (in namespace ``ns``). Raises: RuntimeError with ip's message."""
    cmd = ["ip", *(["-n", ns] if ns else []), *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {r.stderr.strip()}")


class Hosts:
    """Hosts ``name -> address`` on one /24, each its own namespace; a context manager."""

    def __init__(self, addresses: dict[str, str]) -> None:
        self.tag = str(os.getpid() % 100000)
        self.addresses = addresses
        self.switch = f"hwsw{self.tag}"
        self.ns = {h: f"hw{self.tag}{h}" for h in addresses}

    def _veth(self, h: str, side: int) -> str:
        return f"h{self.tag}{h}{side}"  # at most 15 characters

    def __enter__(self) -> "Hosts":
        try:
            ip("netns", "add", self.switch)
            ip("link", "add", "br0", "type", "bridge", ns=self.switch)
            ip("link", "set", "br0", "up", ns=self.switch)
            hosts_file = "127.0.0.1 localhost\n" + "".join(
                f"{a} router-{h}\n" for h, a in self.addresses.items())
            for h, addr in self.addresses.items():
                ns = self.ns[h]
                etc = Path("/etc/netns") / ns
                etc.mkdir(parents=True, exist_ok=True)
                (etc / "hosts").write_text(hosts_file)
                ip("netns", "add", ns)
                ip("link", "add", self._veth(h, 0), "netns", ns, "type", "veth", "peer", "name", self._veth(h, 1),
                   "netns", self.switch)
                ip("addr", "add", f"{addr}/24", "dev", self._veth(h, 0), ns=ns)
                ip("link", "set", self._veth(h, 0), "up", ns=ns)
                ip("link", "set", "lo", "up", ns=ns)
                ip("link", "set", self._veth(h, 1), "master", "br0", ns=self.switch)
                ip("link", "set", self._veth(h, 1), "up", ns=self.switch)
        except Exception:
            self.__exit__()
            raise
        return self

    def wrap(self, host: str) -> list[str]:
        """The command prefix that runs a program on ``host`` (``ip netns exec`` execs it: same pid)."""
        return ["ip", "netns", "exec", self.ns[host]]

    def cut(self, host: str) -> None:
        """Unplug ``host`` from the switch: it can reach no other host (its own loopback still works)."""
        ip("link", "set", self._veth(host, 1), "down", ns=self.switch)

    def heal(self, host: str) -> None:
        ip("link", "set", self._veth(host, 1), "up", ns=self.switch)

    def __exit__(self, *exc: object) -> None:
        for ns in [*self.ns.values(), self.switch]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)  # also removes its veth ends
            shutil.rmtree(Path("/etc/netns") / ns, ignore_errors=True)
