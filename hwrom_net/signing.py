"""Signed protocol messages at the transport boundary (Ed25519, PyNaCl): the core never sees an envelope.

A secured process seals every payload it puts on a shared protocol key (``bcast``, ``inbox``,
``tasks/status``, ``tasks/submit``: what no router's access control can pin end to end) and opens
every payload it hears there before the core gets it. The envelope, bytes::

    MAGIC (b"\\x00HWS1") | header length (2 bytes, big-endian) | header | payload | signature (64)

``header`` is compact JSON ``{"s": society, "f": signer, "i": incarnation, "c": counter}``; the
signature covers everything before it, so it covers the society, the signer, its incarnation
(nanoseconds of wall clock at its start: a restarted process begins its counter again in a newer
incarnation), the per-signer counter, and the payload, whose ``sender`` and ``term`` fields are
the message's own. Receivers check it against the signed roster and refuse, counting
``refused.<reason>``: ``unsigned``, ``bad_envelope``, ``other_society``, ``unknown_sender``,
``revoked``, ``bad_signature``, ``impersonation`` (a robot's payload naming another sender, or a
tool's naming a member) and ``replay`` (a counter seen, or below the window; for a robot, an
incarnation older than the newest seen; for a tool key, one older than the sessions it keeps).
Memory is bounded: one window per robot, at most TOOL_SESSIONS per tool key.
"""

from __future__ import annotations

import itertools
import json
import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nacl.exceptions import BadSignatureError
from nacl.signing import SigningKey

from .roster import Roster

log = logging.getLogger(__name__)

MAGIC = b"\x00HWS1"
SIG_LEN = 64
WINDOW = 64  #: counters this far below the highest seen are still accepted once (reordering across keys)
ROSTER_CHECK_S = 1.0  #: how often a verifier looks whether the roster file changed (a revoke takes effect)
#: classes whose payload's ``sender`` must be the signer itself; a tool signs for clients of any other id
SELF_SENDERS = ("robot", "world", "router")
#: every reason a verifier refuses for (counted ``refused.<reason>``; the core counts its own refusals, such
#: as ``not_member``, under the same prefix)
REASONS = frozenset({"unsigned", "bad_envelope", "other_society", "unknown_sender", "revoked", "bad_signature",
                     "impersonation", "replay"})
TOOL_SESSIONS = 16  #: sessions of one tool key (operators' CLIs, a run's client) that may sign at once


@dataclass(frozen=True)
class SigningFiles:
    """Where a secured process finds its signing seed and the roster (paths only; ``NetConfig`` metadata)."""

    society: str
    member: str
    sign_key: str
    roster: str
    society_pub: str

    def as_metadata(self) -> dict:
        return {"hwrom_signing": self.__dict__.copy()}

    @classmethod
    def from_metadata(cls, meta: Any) -> "SigningFiles | None":
        """Raises: ValueError: the metadata names signing but misses a field."""
        if not isinstance(meta, dict) or "hwrom_signing" not in meta:
            return None
        try:
            return cls(**{k: str(meta["hwrom_signing"][k]) for k in cls.__dataclass_fields__})
        except (KeyError, TypeError) as exc:
            raise ValueError(f"metadata hwrom_signing lacks {exc}") from None


class Signer:
    """Seals payloads as one member; thread-safe (the counter is an atomic ``itertools.count``)."""

    def __init__(self, society: str, member: str, seed: bytes, incarnation: int | None = None) -> None:
        self._key = SigningKey(seed)
        self.incarnation = incarnation if incarnation is not None else time.time_ns()
        self._counter = itertools.count(1)
        self._prefix = (society, member)

    def seal(self, payload: bytes) -> bytes:
        society, member = self._prefix
        header = json.dumps({"s": society, "f": member, "i": self.incarnation, "c": next(self._counter)},
                            separators=(",", ":")).encode()
        frame = MAGIC + len(header).to_bytes(2, "big") + header + payload
        return frame + self._key.sign(frame).signature


class _Window:
    __slots__ = ("incarnation", "top", "mask")

    def __init__(self, incarnation: int) -> None:
        self.incarnation, self.top, self.mask = incarnation, 0, 0

    def accept(self, incarnation: int, counter: int) -> bool:
        """Whether (incarnation, counter) is new; records it if so."""
        if incarnation < self.incarnation:
            return False
        if incarnation > self.incarnation:
            self.incarnation, self.top, self.mask = incarnation, 0, 0
        if counter > self.top:
            shift = counter - self.top
            self.mask = ((self.mask << shift) | 1) & ((1 << WINDOW) - 1) if shift < WINDOW else 1
            self.top = counter
            return True
        back = self.top - counter
        if back >= WINDOW or self.mask >> back & 1:
            return False
        self.mask |= 1 << back
        return True


class _Sessions:
    """The windows of one tool key: every process of the key (``hwrom up``'s client, an operator's
    ``hwrom task submit`` beside it) is an incarnation of its own that signs concurrently, unlike a
    robot, whose newer incarnation ends the older. At most TOOL_SESSIONS are kept; the oldest is
    forgotten first, and an incarnation no newer than the newest one forgotten is refused."""

    __slots__ = ("windows", "floor")

    def __init__(self) -> None:
        self.windows: dict[int, _Window] = {}
        self.floor = -1

    def accept(self, incarnation: int, counter: int) -> bool:
        window = self.windows.get(incarnation)
        if window is None:
            if incarnation <= self.floor:
                return False
            if len(self.windows) >= TOOL_SESSIONS:
                oldest = min(self.windows)
                if incarnation < oldest:
                    return False
                del self.windows[oldest]
                self.floor = oldest
            window = self.windows[incarnation] = _Window(incarnation)
        return window.accept(incarnation, counter)


class Verifier:
    """Opens sealed payloads against the signed roster; refusals go to ``counters`` as ``refused.<reason>``.

    Thread-safe: Zenoh calls each subscription back on its own thread.
    """

    def __init__(self, society: str, roster_path: Path, society_pub: Path, counters: "Counter[str] | None" = None,
                 clock: Any = time.monotonic) -> None:
        self.society = society
        self._paths = (Path(roster_path), Path(society_pub))
        self.counters: Counter[str] = counters if counters is not None else Counter()
        self._clock = clock
        self._lock = threading.Lock()
        self._windows: dict[str, _Window | _Sessions] = {}
        self._roster = Roster.load(*self._paths)
        self._stamp = self._paths[0].stat().st_mtime_ns
        self._checked = clock()

    def _refuse(self, reason: str, who: str = "?") -> None:
        n = self.counters[f"refused.{reason}"] = self.counters[f"refused.{reason}"] + 1
        if n & (n - 1) == 0:  # 1, 2, 4, 8, ...: a flood does not flood the log
            log.warning("refused %s message from %s (%d so far)", reason, who, n)

    def roster(self) -> Roster:
        """The roster, read again when its file changed (at most every ROSTER_CHECK_S); a roster that no
        longer verifies is ignored and the last good one kept."""
        now = self._clock()
        if now - self._checked >= ROSTER_CHECK_S:
            self._checked = now
            try:
                stamp = self._paths[0].stat().st_mtime_ns
                if stamp != self._stamp:
                    self._roster, self._stamp = Roster.load(*self._paths), stamp
            except (OSError, ValueError) as exc:
                log.warning("roster not reloaded: %s", exc)
        return self._roster

    def open(self, data: bytes) -> bytes | None:
        """The payload of a good envelope, or None (counted) for anything else."""
        if not data.startswith(MAGIC):
            self._refuse("unsigned")
            return None
        try:
            n = int.from_bytes(data[5:7], "big")
            header = json.loads(data[7:7 + n])
            society, signer, inc, ctr = header["s"], header["f"], int(header["i"]), int(header["c"])
            if len(data) < 7 + n + SIG_LEN or not isinstance(signer, str):
                raise ValueError("short")
        except (ValueError, KeyError, TypeError):
            self._refuse("bad_envelope")
            return None
        if society != self.society:
            self._refuse("other_society", signer)
            return None
        with self._lock:
            roster = self.roster()
            cls = roster.class_of(signer)
            if cls is None:
                self._refuse("unknown_sender", signer)
                return None
            key = roster.verify_key(signer)
            if key is None:
                self._refuse("revoked", signer)
                return None
        frame, sig = data[:-SIG_LEN], data[-SIG_LEN:]
        try:
            key.verify(frame, sig)
        except BadSignatureError:
            self._refuse("bad_signature", signer)
            return None
        payload = frame[7 + n:]
        if not self._sender_ok(payload, signer, cls, roster):
            self._refuse("impersonation", signer)
            return None
        with self._lock:
            window = self._windows.get(signer)
            if window is None:
                window = self._windows[signer] = _Window(inc) if cls in SELF_SENDERS else _Sessions()
            if not window.accept(inc, ctr):
                self._refuse("replay", signer)
                return None
        return payload

    @staticmethod
    def _sender_ok(payload: bytes, signer: str, cls: str, roster: Roster) -> bool:
        try:
            sender = json.loads(payload).get("sender")
        except (ValueError, AttributeError):
            return True  # not ours to judge: the core counts it malformed
        if sender is None:
            return True
        if cls in SELF_SENDERS:
            return sender == signer
        return roster.class_of(sender) is None  # a tool speaks for clients, never for a member


def from_files(files: SigningFiles, counters: "Counter[str] | None" = None) -> tuple[Signer, Verifier]:
    """Raises: ValueError: a file is missing or unreadable, or the roster does not verify."""
    try:
        seed = bytes.fromhex(Path(files.sign_key).read_text().strip())
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read signing key {files.sign_key}: {exc}") from None
    return (Signer(files.society, files.member, seed),
            Verifier(files.society, Path(files.roster), Path(files.society_pub), counters))
