"""``python -m world_server``: run the world server as its own process.

Example::

    python -m world_server --connect tcp/127.0.0.1:7447 --society demo --seed 1 \\
        --spec-json '{"width": 20, "height": 20}' --log-dir runs/x
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from pathlib import Path

from pydantic import ValidationError

from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, RouterUnreachable, install_stop_handlers
from schemas.scenario import WorldSpec

from .server import run_world


def parser() -> argparse.ArgumentParser:
    """The one definition of the world process's options (``hwrom world`` passes its own through here)."""
    env = os.environ.get
    p = argparse.ArgumentParser(prog="python -m world_server", description=__doc__.splitlines()[0])
    p.add_argument("--connect", action="append", default=None,
                   help="Zenoh endpoint to connect to (repeatable; default $HWROM_CONNECT or tcp/127.0.0.1:7447)")
    p.add_argument("--mode", choices=("client", "peer"), default="client")
    p.add_argument("--society", default=env("HWROM_SOCIETY", "default"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spec-json", default=None, help="WorldSpec as JSON (default: WorldSpec())")
    p.add_argument("--log-dir", type=Path, default=None, help="write world.events.jsonl here")
    p.add_argument("--lease-ms", type=int, default=int(env("HWROM_LEASE_MS", "1000")), help="Zenoh link lease, ms")
    p.add_argument("--wait-router-s", type=float, default=env("HWROM_WAIT_ROUTER_S", "30"),
                   help="started before its router: wait this long for it (s; 0 fails at once)")
    p.add_argument("--zenoh-config", default=env("ZENOH_CONFIG"), help="Zenoh JSON5 config file (or ZENOH_CONFIG)")
    p.add_argument("--sensing-shard", action="store_true",
                   help="sense part of the robots in a second process (worth it from about 500 robots)")
    p.add_argument("--log-level", default="INFO")
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    return parser().parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        spec = WorldSpec.model_validate_json(args.spec_json) if args.spec_json else WorldSpec()
        keys = Keys(args.society)
    except (ValidationError, ValueError) as exc:
        print(f"world_server: bad arguments: {exc}", file=sys.stderr)
        return 2
    connect = args.connect or [e for e in os.environ.get("HWROM_CONNECT", "").split(",") if e] or ["tcp/127.0.0.1:7447"]
    net = NetConfig.from_env(mode=args.mode, connect=tuple(connect),
                             lease_ms=args.lease_ms, config_file=args.zenoh_config,
                             wait_router_s=max(0.0, args.wait_router_s), writer="world")
    stop = threading.Event()
    install_stop_handlers(stop.set)
    try:
        return run_world(spec, args.seed, net, keys, stop=stop, log_dir=args.log_dir, sensing_shard=args.sensing_shard)
    except RouterUnreachable as exc:
        print(f"error: world: {exc}: {exc.hint}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    from hwrom_net.lifecycle import die_with_parent

    die_with_parent()  # started by a supervisor: end with it, however it ends
    sys.exit(main())
