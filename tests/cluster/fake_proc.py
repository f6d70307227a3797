"""A stand-in process for supervisor tests: ``python -m tests.cluster.fake_proc MODE [ARG]``.

- ``exit CODE``: exit with CODE at once (after noting its start in $FAKE_COUNT_FILE)
- ``sleep``: sleep until SIGTERM, then exit 0
"""

import os
import signal
import sys
import time


def main() -> int:
    mode = sys.argv[1]
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))  # before the start is noted: tests wait on it
    count = os.environ.get("FAKE_COUNT_FILE")
    if count:
        with open(count, "a") as fh:
            fh.write(f"{os.getpid()}\n")
    if mode == "exit":
        return int(sys.argv[2])
    while not stop:
        time.sleep(0.05)
    return 0


if __name__ == "__main__":
    sys.exit(main())
