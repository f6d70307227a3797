"""A society across three network hosts on this machine (network namespaces joined by veth pairs),
running exactly the processes of ``deploy/topology.py`` (what ``deploy/docker-compose.yml`` runs):
a router per host (``hwrom router`` with ``deploy/zenoh/router-<h>.json5``, the routers connected to
each other), the world on host a, two robots per host as clients of their own host's router.

The scenario is ``visit`` (8 waypoints), not ``pursuit``: pursuit needs 12 robots and about 90 s
on this machine, which alone is the whole time budget of the real-process tests.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

from hwrom_net.eventlog import write_merged
from hwrom.cli.supervisor import Backoff, RestartPolicy, Spec, Supervisor

from .hosts import Hosts, skip_reason

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.processes]

_reason = skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)


def load_topology():
    spec = importlib.util.spec_from_file_location("topology", ROOT / "deploy" / "topology.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


topo = load_topology()


class Society:
    """The deploy topology's processes, each in its host's namespace, under the one supervisor."""

    def __init__(self, hosts: Hosts, log_dir: Path) -> None:
        self.hosts, self.log_dir = hosts, log_dir
        self.sup = Supervisor(log_dir, grace_s=5.0, new_session=True)
        self.cmds = topo.commands(str(ROOT / "deploy" / "zenoh"), str(ROOT / "deploy" / "hwrom"), str(log_dir))

    def start(self, client_timeout_s: float = 90.0) -> None:
        for name, c in self.cmds.items():  # routers first (the dict lists them first); their connects retry
            # restart on failure, as compose's `restart:` does: a client that finds its router not yet
            # listening exits 1 and comes back
            self.sup.add(Spec(name, ["hwrom.cli.main", *c["argv"]], wrap=self.hosts.wrap(c["host"]),
                              env={"PYTHONPATH": str(ROOT)}, restart=RestartPolicy.parse("on-failure:5"),
                              backoff=Backoff(initial_s=0.3, max_s=2.0)), start=True)
        self.sup.add(Spec("client", ["tests.netns.society_client", "--connect", topo.router_endpoint("a"),
                                     "--society", topo.SOCIETY, "--scenario", topo.SCENARIO,
                                     "--robots", str(len(topo.ROBOTS)), "--timeout-s", str(client_timeout_s)],
                          wrap=self.hosts.wrap("a"), env={"PYTHONPATH": str(ROOT)},
                          restart=RestartPolicy.parse("on-failure:5"), backoff=Backoff(initial_s=0.3, max_s=2.0)),
                     start=True)

    def client_lines(self) -> dict[str, dict]:
        out = {}
        log = self.log_dir / "client.log"
        for line in log.read_text(errors="replace").splitlines() if log.is_file() else []:
            if line.startswith("{"):
                d = json.loads(line)
                out[d["phase"]] = d
        return out

    def wait(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.sup.tick()
            given_up = [r.name for r in self.sup.replicas.values() if r.state == "exited" and r.name != "client"]
            assert not given_up, f"exited for good: {given_up}\n{self.logs()}"
            time.sleep(0.2)
        return predicate()

    def client_done(self) -> bool:
        c = self.sup.replicas["client"]
        return c.state == "exited" or "end" in self.client_lines()

    def events(self) -> list[dict]:
        """Every process's events: robots buffer theirs, so only once every process is stopped."""
        self.sup.stop_all(order=["world", "router-c", "router-b", "router-a"])
        return write_merged(self.log_dir)

    def leaders(self, host: str) -> dict[str, list]:
        """``{robot: [leader, term]}`` of the robots reachable from ``host`` now (their stats queryables)."""
        r = subprocess.run([*self.hosts.wrap(host), sys.executable, "-m", "tests.netns.leaders", "--connect",
                            topo.router_endpoint(host), "--society", topo.SOCIETY], capture_output=True, text=True,
                           timeout=30, cwd=ROOT)
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
        return json.loads(lines[-1]) if lines else {}

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}" for p in sorted(self.log_dir.glob("*.log")))


@pytest.fixture
def society(tmp_path):
    with Hosts(topo.HOSTS) as hosts:
        s = Society(hosts, tmp_path)
        try:
            yield s
        finally:
            s.sup.stop_all(order=["world", "router-c", "router-b", "router-a"])


def host_of(robot: str) -> str:
    return topo.ROBOTS.get(robot, "?")


def one_leader_per_term(events: list[dict]) -> dict[int, set[str]]:
    terms: dict[int, set[str]] = defaultdict(set)
    for e in events:
        if e.get("name") == "elected":
            terms[e["term"]].add(e["data"]["leader"])
    return {t: ls for t, ls in terms.items() if len(ls) > 1}


HOLD = {"confirmed", "organising"}
RELEASE = {"done", "failed", "withdrew", "orphaned", "released"}


def held_at_stop(events: list[dict]) -> set[str]:
    """Tasks some robot still held when we stopped the run (a holding runs from confirmed/organising
    to done/failed/withdrew/orphaned/released, the run-event vocabulary)."""
    holding: dict[str, set[str]] = defaultdict(set)
    for e in events:
        task = e["data"].get("task")
        if e.get("name") in HOLD:
            holding[e["robot"]].add(task)
        elif e.get("name") in RELEASE and not (e["name"] == "orphaned" and "holder" in e["data"]):
            holding[e["robot"]].discard(task)  # (a manager's `orphaned` names the holder: not a release)
    return set().union(*holding.values()) if holding else set()


def lost_tasks(events: list[dict]) -> set[str]:
    """Tasks the society accepted that no event shows done, and that no robot still held at the end."""
    accepted = {e["data"]["task"] for e in events if e.get("name") == "goal_accepted" and e["data"].get("team") == "society"}
    finished = {e["data"]["task"] for e in events if e.get("name") in ("done", "goal_done")}
    return accepted - finished - held_at_stop(events)


def test_cutting_a_host_off_and_healing_it(society):
    """The society across three hosts does the scenario while one host is cut off and healed (one society
    start for both: the fault-free run is the same until the cut)."""
    # the client's clock runs from the start, through the cut and the heal (up to 70 s of waits here):
    # it ends as soon as every task is done, so a generous limit costs a passing run nothing
    society.start(client_timeout_s=150)
    assert society.wait(lambda: "submitted" in society.client_lines(), 90), society.logs()

    def settled() -> bool:  # one leader, known to every robot on every host
        seen = society.leaders("a")
        return len(seen) == len(topo.ROBOTS) and len({v[0] for v in seen.values()}) == 1

    # one society before the cut: a host whose router joined the others late elected its own leader of term 1,
    # and the two settle once their heartbeats cross (asserted at once, it failed a fresh clone's CI)
    assert society.wait(settled, 30), society.leaders("a")
    before = society.leaders("a")
    old = before["a1"][0]
    society.hosts.cut("c")
    # the side with a majority of the roster (hosts a and b hold four of its five voters) goes on, and elects
    # a successor if the leader was on c; c, a minority of the voters, elects nobody (before the roster, the
    # side without the leader elected one of its own, in a term of its own)
    major = {r for r, h in topo.ROBOTS.items() if h != "c"}
    minor = set(topo.ROBOTS) - major

    def major_side_led() -> bool:
        seen = society.leaders("a")
        return bool(seen) and set(seen) <= major and all(v[0] in major for v in seen.values())

    def minor_side_elected() -> bool:
        return any(v[0] in minor and v[0] != old for v in society.leaders("c").values())

    assert society.wait(major_side_led, 30), (old, society.leaders("a"))
    assert not society.wait(minor_side_elected, 8), (old, society.leaders("c"))  # (past every suspicion)
    society.hosts.heal("c")
    assert society.wait(settled, 30), society.leaders("a")
    assert society.wait(society.client_done, 160), society.logs()
    end = society.client_lines().get("end")
    assert end is not None, society.logs()
    events = society.events()
    workers = {e["robot"] for e in events if e.get("name") == "done"}
    assert len({host_of(r) for r in workers}) >= 2, workers  # robots on several hosts did the work
    # over the whole run, the start included: a host whose router joined the others late is a partition at
    # the routers, and before the roster each side could elect its own leader of term 1 (seen once, under the
    # suite's load); now each side needs a majority of the same five voters
    assert not one_leader_per_term(events), one_leader_per_term(events)[:1]
    assert not lost_tasks(events)
    # after the heal the higher term leads: a holder from the other side is given its task back or told to
    # stop, and the leader that stepped down hands its book over (what it saw done is done): every task is
    # done by the end (it xfailed here before: a done reported to the deposed leader was lost)
    unfinished = sorted(t for t, state in end["tasks"].items() if state != "done")
    assert not unfinished, (unfinished, sorted(held_at_stop(events)), end["duration_s"])
