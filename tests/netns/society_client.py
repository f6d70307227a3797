"""A client inside one namespace: waits for the robots and the world, submits a scenario's tasks,
waits until every one is final; prints one JSON line per phase on stdout.

``python -m tests.netns.society_client --connect E --society S --scenario visit --robots N --timeout-s T``
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from hwrom.cli.client import open_client
from hwrom.cli.scenario import load
from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig


def say(**kw: object) -> None:
    print(json.dumps(kw), flush=True)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--society", required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--robots", type=int, required=True)
    p.add_argument("--timeout-s", type=float, default=60.0)
    a = p.parse_args()
    sc = load(a.scenario, society=a.society)
    transport, client = open_client(NetConfig(connect=(a.connect,)), Keys(a.society), "netns-client")
    try:
        up = client.wait_for(lambda: len(client.alive_robots()) >= a.robots and client.world_up(), 60, poll_s=0.3)
        say(phase="up", ok=up, robots=client.alive_robots())
        if not up:
            return 1
        t0 = time.monotonic()
        for task in sc.tasks:
            client.submit(task)
        say(phase="submitted", tasks=[t.id for t in sc.tasks])
        client.wait_for(lambda: all(t.final for t in client.tracks.values()), a.timeout_s, poll_s=0.2)
        tracks = client.tracks.values()
        say(phase="end", duration_s=round(time.monotonic() - t0, 2), leader=client.leader, term=client.term,
            tasks={t.task.id: t.state for t in tracks}, robots={t.task.id: t.robot for t in tracks})
        return 0 if all(t.state == "done" for t in tracks) else 1
    finally:
        transport.close()


if __name__ == "__main__":
    sys.exit(main())
