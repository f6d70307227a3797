"""Print each reachable robot's society leader and term, from its ``stats`` queryable, as one JSON
object ``{robot: [leader, term]}``: ``python -m tests.netns.leaders --connect E --society S``."""

from __future__ import annotations

import argparse
import json
import sys

from hwrom.cli.client import open_client
from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--society", required=True)
    a = p.parse_args()
    transport, client = open_client(NetConfig(connect=(a.connect,)), Keys(a.society), "netns-leaders")
    try:
        stats = client.stats(timeout_s=1.0)
        print(json.dumps({r: [s.get("leader"), s.get("term")] for r, s in sorted(stats.items())}), flush=True)
        return 0
    finally:
        transport.close()


if __name__ == "__main__":
    sys.exit(main())
