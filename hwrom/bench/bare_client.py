"""The floor of a robot process's start: a Zenoh client that only joins (a session and a token).

``python -m hwrom.bench.bare_client --connect ENDPOINT --society S --id ID`` opens a
client session, declares the liveliness token a robot would (``alive/<id>``)
and waits for SIGTERM or SIGINT, closing its session on the way out. It imports
nothing of the product but the transport, so ``hwrom bench startup`` can set
a robot's memory and time to join beside it.
"""

from __future__ import annotations

import argparse
import sys
import threading
from typing import Sequence

from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, Transport, install_stop_handlers


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hwrom.bench.bare_client", description=__doc__.split("\n")[0])
    p.add_argument("--connect", required=True)
    p.add_argument("--society", required=True)
    p.add_argument("--id", required=True, dest="client_id")
    p.add_argument("--lease-ms", type=int, default=1000)
    a = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop.set)
    with Transport(NetConfig(mode="client", connect=(a.connect,), lease_ms=a.lease_ms)) as t:
        t.token(Keys(a.society).alive(a.client_id))
        while not stop.wait(0.5):  # wakes now and then: a signal may land on one of zenoh's threads
            pass
    return 0


if __name__ == "__main__":
    from hwrom_net.lifecycle import die_with_parent

    die_with_parent()  # started by a supervisor: end with it, however it ends
    sys.exit(main())
