"""The world server's hot wire paths: Sensing straight to JSON bytes, VelocityCommand fast parse.

Both are shortcuts of :mod:`schemas.codec` for the two messages the world
handles once per robot per sensing tick; neither changes what is on the wire.

* :func:`encode_sensing` writes each ``Sensing`` as JSON text directly from
  the world's arrays, with no model in between. Floats are Python ``repr``
  (shortest round-trip), so :func:`schemas.codec.decode` of the bytes gives a
  model *equal* to the one :func:`world_server.sensing.build_sensing` builds
  (tests assert it with hypothesis and on benchmark worlds). The bytes may
  differ from ``encode(model)`` in float spelling only (``1e-05`` vs
  ``1e-5``). Arrays are checked finite in bulk first; if anything is not
  finite it falls back to the validated model path, which raises: a
  non-finite value is never emitted.
* :func:`parse_command` accepts only the canonical encoding of a
  ``VelocityCommand`` (the exact bytes ``codec.encode`` writes: fixed key
  order, no whitespace, plain JSON numbers) and returns ``None`` for anything
  else, which then goes through the full pydantic decode. Everything it
  accepts pydantic accepts with the same values, so what is rejected and how
  it is counted cannot change (tests compare it with ``codec.decode``).
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple

import numpy as np
from pydantic_core import to_json

from schemas._base import PROTOCOL_VERSION
from schemas.codec import RemoteInputError, decode, encode
from schemas.world import VelocityCommand

from . import kernels, sensing

# --- Sensing -----------------------------------------------------------------------

_SENSING = (b'{"kind":"sensing","v":' + str(PROTOCOL_VERSION).encode() + b',"robot":%s,"seq":%d,"t":%s,"x":%s,'
            b'"y":%s,"theta":0.0,"vx":%s,"vy":%s,"battery":%s,"actuator_ok":%s,"sensor_ok":%s,"radio_ok":%s,'
            b'"neighbours":[%s],"targets":[%s],"rays":[%s],"ray_max":%s}')
_NEIGHBOUR = b'{"id":%s,"x":%s,"y":%s,"vx":%s,"vy":%s}'
_TARGET = b'{"id":%s,"kind":%s,"x":%s,"y":%s,"vx":%s,"vy":%s}'
_BOOL = (b"false", b"true")
#: The constant parts around each field, for the compiled assembler (:func:`world_server.kernels.assemble_sensing`),
#: then the separator between neighbour entries.
_SENSING_PIECES = re.split(rb"%[sd]", _SENSING) + [b","]
_NEIGHBOUR_PIECES = re.split(rb"%[sd]", _NEIGHBOUR)

_quoted: dict[str, bytes] = {}  #: id -> its JSON string literal (ids repeat every tick)
_QUOTED_MAX = 1 << 16


def quote(s: str) -> bytes:
    """``s`` as a JSON string literal, the way ``codec.encode`` writes it."""
    return to_json(s)


def _q(s: str) -> bytes:
    got = _quoted.get(s)
    if got is None:
        if len(_quoted) >= _QUOTED_MAX:
            _quoted.clear()
        got = _quoted[s] = to_json(s)
    return got


def _floats(a: np.ndarray) -> list[bytes]:
    """Every value of ``a`` (finite floats, row-major) as the JSON text pydantic writes for it.

    One call into pydantic-core's serializer for the whole array: its float
    formatting is the one ``codec.encode`` uses, and about 15x cheaper than
    Python's ``repr`` per float on these machines.
    """
    flat = np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
    if len(flat) == 0:
        return []
    return to_json(flat.tolist())[1:-1].split(b",")


def _columns(a: np.ndarray) -> list[list[bytes]]:
    """The spelled floats of each column of ``a`` ``(n, k)``, as ``k`` lists of ``n``."""
    n = a.shape[0]
    f = _floats(a.T)
    return [f[c * n:(c + 1) * n] for c in range(a.shape[1])]


def _rows(a: np.ndarray) -> list[bytes]:
    """Each row of ``a`` ``(n, k)`` as the comma-separated spelled floats inside its JSON array."""
    n, k = a.shape
    if n == 0:
        return []
    if k == 0:
        return [b""] * n
    return to_json(np.ascontiguousarray(a, dtype=np.float64).tolist())[2:-2].split(b"],[")


class EncodedSensing(NamedTuple):
    """One tick of sensing as wire bytes, aligned with the robot ids asked for."""

    robots: list[str]
    payloads: list[bytes]
    neighbours: int  #: neighbour entries over all messages (for the benchmark)


def encode_sensing(*, t: float, rows: np.ndarray, ids: list[str], seq: np.ndarray, pose: np.ndarray,
                   vel: np.ndarray, battery: np.ndarray, actuator_ok: np.ndarray, sensor_ok: np.ndarray,
                   radio_ok: np.ndarray, rays: np.ndarray, ray_max: np.ndarray,
                   neighbours: tuple[np.ndarray, np.ndarray], all_pos: np.ndarray, targets: list[list[int]],
                   target_ids: list[str], target_pos: np.ndarray, target_vel: np.ndarray,
                   target_kinds: list[str] | None = None, quoted_ids: list[bytes] | None = None) -> EncodedSensing:
    """JSON bytes of one :class:`~schemas.world.Sensing` per row of ``rows``.

    Same arguments and meaning as :func:`world_server.sensing.build_sensing`;
    ``codec.decode`` of each payload equals the model that function builds.
    ``quoted_ids``, if given, is each of ``ids`` as its JSON string literal
    (the world keeps them, so ids are not re-quoted every tick).

    Raises:
        pydantic.ValidationError: a value is not finite (the validated path
            names it); nothing is returned, so nothing non-finite is published.
    """
    indptr, heard = neighbours
    rows = np.asarray(rows, dtype=np.intp)
    robots = [ids[i] for i in rows.tolist()]
    n, n_rays = len(rows), rays.shape[1]
    arrays = (pose, vel, battery, rays, ray_max, all_pos, target_pos, target_vel)
    if not (math.isfinite(t) and t >= 0.0 and all(np.isfinite(a).all() for a in arrays)
            and (n == 0 or int(seq[rows].min()) >= 0) and (n_rays == 0 or n == 0 or float(rays.min()) >= 0.0)
            and (n == 0 or float(ray_max[rows].min()) >= 0.0)):
        # Let pydantic name the bad field (it raises); never write it by hand.
        models = sensing.build_sensing(t=t, rows=rows, ids=ids, seq=seq, pose=pose, vel=vel, battery=battery,
                                 actuator_ok=actuator_ok, sensor_ok=sensor_ok, radio_ok=radio_ok, rays=rays,
                                 ray_max=ray_max, neighbours=neighbours, all_pos=all_pos, targets=targets,
                                 target_ids=target_ids, target_pos=target_pos, target_vel=target_vel,
                                 target_kinds=target_kinds, validate=True)
        return EncodedSensing(robots, [encode(s) for s in models], len(heard))
    quoted = [_q(r) for r in ids] if quoted_ids is None else quoted_ids
    heard_l = heard.tolist()
    mark = np.zeros(len(ids), dtype=bool)
    mark[heard] = True  # cheaper than np.unique for row indices
    hr = np.flatnonzero(mark)  # the robots heard this tick: each one's entry is written once
    seen = sorted({j for js in targets for j in js})
    tg_s = [b""] * n
    if seen:
        f = _floats(np.column_stack([target_pos[seen], target_vel[seen]]))
        kinds = target_kinds or ["evader"] * len(target_ids)
        tg_frag = {j: _TARGET % (_q(target_ids[j]), _q(kinds[j]), f[4 * k], f[4 * k + 1], f[4 * k + 2], f[4 * k + 3])
                   for k, j in enumerate(seen)}
        tg_s = [b",".join([tg_frag[j] for j in js]) if js else b"" for js in targets]
    # Per robot: x, y, vx, vy, battery, ray_max, then its rays.
    table = np.empty((n, 6 + n_rays))
    table[:, 0:2] = pose
    table[:, 2:4] = vel[rows]
    table[:, 4] = np.clip(battery[rows], 0.0, 1.0)
    table[:, 5] = ray_max[rows]
    table[:, 6:] = rays
    if kernels.AVAILABLE and n:
        # Every float spelled by pydantic-core in one call; the compiled assembler only copies bytes.
        heard_at = np.full(len(ids), -1, dtype=np.int64)
        heard_at[hr] = np.arange(len(hr))
        flat = np.concatenate([table.reshape(-1), np.column_stack([all_pos[hr], vel[hr]]).reshape(-1)])
        flags = np.column_stack([actuator_ok[rows], sensor_ok[rows], radio_ok[rows]]).astype(np.int64)
        payloads = kernels.assemble_sensing(
            floats=to_json(flat.tolist())[1:-1], n=n, n_rays=n_rays, n_floats=len(flat), quoted=quoted, rows=rows,
            seq=seq[rows], t=to_json(t), flags=flags, indptr=indptr, heard=heard, heard_at=heard_at,
            targets=tg_s, sensing_pieces=_SENSING_PIECES, neighbour_pieces=_NEIGHBOUR_PIECES, bools=_BOOL)
        return EncodedSensing(robots, payloads, len(heard_l))
    # Without numba: every per-message loop below is a map or zip over C-level callables
    # (``bytes.__mod__``, ``bytes.join``, ``list.__getitem__``): this runs once
    # per robot per tick, and Python-level indexing per field was most of its cost.
    frag: list[bytes] = []
    if heard_l:
        hr_l = hr.tolist()
        frag = [b""] * len(ids)
        xs, ys, vxs, vys = _columns(np.column_stack([all_pos[hr], vel[hr]]))
        for j, f in zip(hr_l, map(_NEIGHBOUR.__mod__, zip([quoted[j] for j in hr_l], xs, ys, vxs, vys))):
            frag[j] = f
    heard_s = list(map(frag.__getitem__, heard_l))
    ptr = indptr.tolist()
    nb_s = list(map(b",".join, map(heard_s.__getitem__, map(slice, ptr, ptr[1:]))))
    xs, ys, vxs, vys, bats, maxes = _columns(table[:, :6])
    ray_s = _rows(table[:, 6:])
    t_s = [to_json(t)] * n
    payloads = list(map(_SENSING.__mod__, zip(
        [quoted[i] for i in rows.tolist()], seq[rows].tolist(), t_s, xs, ys, vxs, vys, bats,
        map(_BOOL.__getitem__, actuator_ok[rows].tolist()), map(_BOOL.__getitem__, sensor_ok[rows].tolist()),
        map(_BOOL.__getitem__, radio_ok[rows].tolist()), nb_s, tg_s, ray_s, maxes)))
    return EncodedSensing(robots, payloads, len(heard_l))


# --- VelocityCommand ------------------------------------------------------------------

#: A JSON number with a fraction or an exponent: what pydantic writes for every float.
#: Integer tokens (``0``, ``-0``, ``12``) go to pydantic, whose int-to-float rules then apply.
_NUM = rb"-?(?:0|[1-9][0-9]{0,19})(?:\.[0-9]{1,20}(?:[eE][+-]?[0-9]{1,3})?|[eE][+-]?[0-9]{1,3})"
#: Exactly what ``codec.encode(VelocityCommand(...))`` writes (v is the protocol version).
_CMD = re.compile(rb'\{"kind":"cmd","v":' + str(PROTOCOL_VERSION).encode()
                  + rb',"robot":"([A-Za-z0-9][A-Za-z0-9_.\-]{0,63})","seq":(?:0|[1-9][0-9]{0,17}),'
                  rb'"vx":(' + _NUM + rb'),"vy":(' + _NUM + rb')\}')
_match = _CMD.fullmatch


def parse_command(payload: bytes) -> tuple[str, float, float] | None:
    """``(robot, vx, vy)`` of a canonically encoded VelocityCommand, else None (use ``codec.decode``).

    Never accepts what ``codec.decode`` rejects and never returns other
    values than it would: the pattern admits only valid JSON for a valid
    command, in the one layout the codec writes. ``vx``/``vy`` may be huge
    (``1e999`` is inf, as in pydantic): range and finiteness are the world's
    checks (:meth:`World.set_command`), as on the slow path.
    """
    m = _match(payload)
    if m is None:
        return None
    robot, vx, vy = m.groups()
    return robot.decode("ascii"), float(vx), float(vy)  # float() rounds correctly, as pydantic's parser


def decode_command(payload: bytes) -> tuple[str, float, float]:
    """``(robot, vx, vy)`` of a VelocityCommand payload, by the fast path when it applies.

    Raises:
        RemoteInputError: not a valid message, or a valid one of another kind.
    """
    got = parse_command(payload)
    if got is not None:
        return got
    msg = decode(payload)
    if not isinstance(msg, VelocityCommand):
        raise RemoteInputError(f"expected VelocityCommand, got kind {getattr(msg, 'kind', '?')!r}")
    return msg.robot, msg.vx, msg.vy
