"""``python -m robot_agent --id r01 --connect tcp/127.0.0.1:7447``: one robot process.

This is the one definition of a robot process's command line: ``hwrom robot``
passes its arguments here unchanged. Settings that may come from the
environment: ``HWROM_SOCIETY``, ``HWROM_CONNECT`` (comma-separated),
``HWROM_LEASE_MS``, ``HWROM_HEARTBEAT_S``, ``HWROM_SUSPECT_S``, ``ZENOH_CONFIG``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import sys
from pathlib import Path

from pydantic import ValidationError

from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, RouterUnreachable
from schemas import CooperativeRobot, Interface, Norms, Profile, WebPolicy
from schemas._base import IDENT_PATTERN
from schemas.scenario import FailureDetection

from .agent import AgentOptions, run_robot
from .core import ElectionTimes, Quorum
from .kinds.base import Bounds, Discovery

PROG = "python -m robot_agent"


def build_profile(robot_id: str, keys: Keys, profile_json: str | None) -> CooperativeRobot:
    """The robot's CR frame from a :class:`schemas.Profile` JSON (or defaults).

    Raises:
        ValidationError: the JSON is not a valid profile.
    """
    prof = Profile.model_validate_json(profile_json) if profile_json else Profile()
    return CooperativeRobot(id=robot_id, capability=prof.capability, resource=prof.resource,
                            interface=Interface(key_prefix=keys.inbox(robot_id)))


def read_json_or_file(value: str | None) -> str | None:
    """Inline JSON, or the text of a JSON or TOML file (TOML turned into JSON).

    Raises:
        ValueError: not inline JSON and no readable file, or a TOML file that does not parse.
    """
    if value is None:
        return None
    if value.lstrip().startswith("{"):
        return value
    p = Path(value)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"{value}: {exc.strerror or exc}") from None
    if p.suffix == ".toml":
        import tomllib

        try:
            return json.dumps(tomllib.loads(text))
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{value}: {exc}") from None
    return text


def parser() -> argparse.ArgumentParser:
    env = os.environ.get
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--id", required=True, help="robot id, unique in the society")
    p.add_argument("--society", default=env("HWROM_SOCIETY", "default"), help="society name (key prefix)")
    p.add_argument("--connect", action="append", default=None,
                   help="Zenoh endpoint of a router (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", default=env("ZENOH_CONFIG"), help="Zenoh JSON5 config file")
    p.add_argument("--lease-ms", type=int, default=int(env("HWROM_LEASE_MS", "1000")),
                   help="Zenoh link lease (ms): how fast a frozen peer is noticed")
    p.add_argument("--wait-router-s", type=float, default=env("HWROM_WAIT_ROUTER_S", "30"),
                   help="started before its router: wait this long for it (s; 0 fails at once)")
    p.add_argument("--profile", "--profile-json", dest="profile", default=None,
                   help="profile: a TOML/JSON file or inline JSON")
    p.add_argument("--web", default=None, help="the horizontal web's policy: inline JSON (default: off)")
    p.add_argument("--norms", "--norms-json", dest="norms", default=None, help="norms: a TOML/JSON file or inline JSON")
    p.add_argument("--log-dir", type=Path, default=None, help="write <id>.events.jsonl here")
    p.add_argument("--fixed-pose", default=None, help="x,y: run without a world (tasks finish at once)")
    p.add_argument("--election-grace-s", type=float, default=ElectionTimes.grace_s)
    p.add_argument("--heartbeat-s", type=float, default=env("HWROM_HEARTBEAT_S", str(ElectionTimes.heartbeat_s)),
                   help="as society or team leader, tell the members we are there this often (s)")
    p.add_argument("--suspect-s", type=float, default=env("HWROM_SUSPECT_S", str(ElectionTimes.suspect_s)),
                   help="suspect a leader (society or team) not heard for this long, and elect another (s); "
                        "must exceed --heartbeat-s")
    p.add_argument("--voters", default=env("HWROM_VOTERS", ""),
                   help="id,id,...: the society's first roster of voters, the same for every robot "
                        "(docs/protocol.md); none: the first leader makes one")
    p.add_argument("--max-voters", type=int, default=int(env("HWROM_MAX_VOTERS", "5")),
                   help="the roster's bound; the other robots are members without a vote")
    p.add_argument("--capture-pursuers", type=int, default=Discovery.pursuers, help="ring size of a capture")
    p.add_argument("--capture-ring-m", type=float, default=Discovery.ring_m, help="ring radius, m")
    p.add_argument("--wander", default=None, help="x0,y0,x1,y1: idle robots roam this box")
    p.add_argument("--arena", default=None, help="x0,y0,x1,y1: the known map's walls (closes capture rings)")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def _first_error(exc: ValidationError) -> str:
    e = exc.errors()[0]
    return f"field {'.'.join(str(x) for x in e['loc'])}: {e['msg']}"


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO, stream=sys.stderr,
                        format=f"%(asctime)s {a.id} %(levelname)s %(name)s: %(message)s")
    try:
        keys = Keys(a.society)
        profile = build_profile(a.id, keys, read_json_or_file(a.profile))
        norms = Norms.model_validate_json(read_json_or_file(a.norms) or "{}")
        web = WebPolicy.model_validate_json(a.web or "{}")
        pose = tuple(float(v) for v in a.fixed_pose.split(",")) if a.fixed_pose else None
        if pose is not None and len(pose) != 2:
            raise ValueError("--fixed-pose takes x,y")
        wander = _box("--wander", a.wander)
        arena = _box("--arena", a.arena)
        if not 1 <= a.capture_pursuers <= 16 or not a.capture_ring_m > 0:
            raise ValueError("--capture-pursuers takes 1..16 and --capture-ring-m a positive number")
        if not 100 <= a.lease_ms <= 600_000:
            raise ValueError(f"--lease-ms takes 100..600000, got {a.lease_ms}")
        detection = _detection(a.heartbeat_s, a.suspect_s)
        quorum = _quorum(a.voters, a.max_voters)
    except ValidationError as exc:
        print(f"error: robot {a.id}: {_first_error(exc)}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: robot {a.id}: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    from .kinds.installed import load_installed

    for broken in load_installed().broken:  # the robot runs on without it: its tasks are refused as unknown
        print(f"warning: robot {a.id}: {broken}", file=sys.stderr)
    connect = a.connect or [e for e in os.environ.get("HWROM_CONNECT", "").split(",") if e] or ["tcp/127.0.0.1:7447"]
    net = NetConfig.from_env(connect=tuple(connect), lease_ms=a.lease_ms, config_file=a.zenoh_config,
                             wait_router_s=max(0.0, a.wait_router_s), writer=a.id)
    times = ElectionTimes(grace_s=a.election_grace_s, heartbeat_s=detection.heartbeat_s,
                          suspect_s=detection.suspect_s)
    opts = AgentOptions(log_dir=a.log_dir, fixed_pose=pose, times=times, quorum=quorum,
                        discovery=Discovery(pursuers=a.capture_pursuers, ring_m=a.capture_ring_m, bounds=arena),
                        wander=wander, web=web)
    try:
        return run_robot(profile, net, keys, norms, opts, install_signals=True)
    except RouterUnreachable as exc:
        print(f"error: robot {a.id}: {exc}: {exc.hint}", file=sys.stderr)
        return 1


def _detection(heartbeat_s: float, suspect_s: float) -> FailureDetection:
    """The failure-detection norms, checked as a scenario's ``[failure_detection]`` is.

    Raises:
        ValueError: naming the flag (``--suspect-s: must exceed heartbeat_s (1 s), got 0.5 s``).
    """
    try:
        return FailureDetection(heartbeat_s=heartbeat_s, suspect_s=suspect_s)
    except ValidationError as exc:
        e = exc.errors()[0]
        field, msg = ".".join(str(x) for x in e["loc"]), e["msg"].removeprefix("Value error, ")
        if not field:  # the check across both fields names its field first
            field, msg = msg.split(": ", 1)
        raise ValueError(f"--{field.replace('_', '-')}: {msg}") from None


def _quorum(voters: str, max_voters: int) -> Quorum:
    """``--voters id,id,...`` and ``--max-voters`` as a :class:`Quorum`.

    Raises:
        ValueError: naming the flag (``--voters: 6 ids, more than max_voters (5)``).
    """
    ids = tuple(v.strip() for v in voters.split(",") if v.strip())
    for rid in ids:
        if not re.fullmatch(IDENT_PATTERN, rid):
            raise ValueError(f"--voters: {rid!r} is not a robot id")
    try:
        return Quorum(voters=ids, max_voters=max_voters)
    except ValueError as exc:
        field, msg = str(exc).split(": ", 1)
        raise ValueError(f"--{field.replace('_', '-')}: {msg}") from None


def _box(flag: str, arg: str | None) -> tuple[float, float, float, float] | None:
    """``x0,y0,x1,y1`` as four finite floats with x0 < x1 and y0 < y1 (a :class:`Bounds`), or None.

    Raises:
        ValueError: naming ``flag``.
    """
    if arg is None:
        return None
    try:
        return Bounds.model_validate([float(v) for v in arg.split(",")]).as_tuple()
    except ValueError:  # a bad float, or pydantic's ValidationError (a ValueError too)
        raise ValueError(f"{flag} takes x0,y0,x1,y1, finite, with x0 < x1 and y0 < y1; got {arg!r}") from None


if __name__ == "__main__":
    from hwrom_net.lifecycle import die_with_parent

    die_with_parent()  # started by a supervisor: end with it, however it ends
    sys.exit(main())
