"""The ``forge`` fault on real processes: the harness's own Zenoh sessions put hostile traffic at a rate.

A secured run (``hwrom chaos --secure``) has a keystore (``<run dir>/keys``, or ``--keys``). A forge
aimed at robot R opens, for as long as it lasts:

* ``insider``: a session with R's own certificate (a compromised robot: the routers admit it, and
  their access control lets it put under the keys that name R, ``bcast/R`` and ``inbox/*/R``), and
  a :class:`hwrom.harness.hostile.Forger` holding R's real signing key;
* ``outsider``: no certificate is admitted by the routers (mutual TLS refuses it before any message:
  no robot counts that), so the outsider's bytes ride a session of the harness's tool certificate
  (``cli``), on ``inbox/<robot>/cli``: what an outsider's bytes would be if a tool's link relayed
  them, judged by the robots' verifiers.

Both also hear the society's broadcasts raw (their envelopes are replayed later). Refusals are
counted by the robots themselves (``refused.<reason>`` in their counters, gathered into the run's
report under ``messages.refused``); what was sent, by kind, and the refusals expected, by reason,
go under the report's ``hostile``.
"""

from __future__ import annotations

import hashlib
import random
import threading
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any

from hwrom_net.keys import Keys
from hwrom_net.secure import Identity, tls_pairs
from hwrom_net.transport import NetConfig, open_session

from .hostile import Forger

TOOL = "cli"  #: the tool certificate an outsider's bytes ride (the run's client's; a second session of it)
MAX_BURST = 50  #: messages one pump may send (a loop that fell far behind does not flood at once)
OURS_KEPT = 4096  #: digests of the forges' own puts kept, so that no forge replays a forgery as a real envelope


def run_keys(run_dir: Path, keys_dir: Path | None) -> Path | None:
    """The keystore of a secured run: ``keys_dir``, else the run's throwaway keys; None when unsecured."""
    if keys_dir is not None:
        return Path(keys_dir)
    throwaway = Path(run_dir) / "keys"
    return throwaway if (throwaway / "roster.json").exists() else None


class HostileSender:
    """One forge while it lasts: a session, a forger, a rate. ``pump(now)`` sends what is due.

    Raises (constructor): ValueError: the run is not secured, or the robot has no keys in its keystore.
    """

    def __init__(self, mode: str, robot: str, rate_hz: float, members: list[str], keys: Keys, keys_root: Path,
                 endpoint: str, lease_ms: int, seed: int, stats: "HostileStats") -> None:
        member = robot if mode == "insider" else TOOL
        ident = Identity(keys_root, member)
        if not ident.cert.exists():
            raise ValueError(f"forge {mode}: no certificate of {member} in {keys_root}")
        seed_bytes = bytes.fromhex(ident.sign_key.read_text().strip()) if mode == "insider" else None
        self.forger = Forger(keys.society, mode, members, random.Random(f"forge/{seed}/{mode}/{robot}"),
                             as_id=robot if mode == "insider" else None, seed=seed_bytes)
        self.mode, self.robot, self.member, self.keys, self.stats = mode, robot, member, keys, stats
        self.step = 1.0 / rate_hz
        self._session: Any = open_session(NetConfig(connect=(endpoint,), lease_ms=lease_ms,
                                                    extra=tls_pairs(ident, listen=False)))
        self._lock = threading.Lock()  # the capture callback runs on Zenoh's thread
        self._sub = self._session.declare_subscriber(Keys.heard_on(keys.bcast), self._heard)
        self._next = time.monotonic()

    def _heard(self, sample: Any) -> None:
        data = bytes(sample.payload.to_bytes())
        if self.stats.ours(data):  # an insider's forgery on bcast/<it>: the society's key, not a real envelope
            return
        with self._lock:
            self.forger.capture(data, None, time.monotonic())

    def pump(self, term: int, now: float) -> None:
        """Send every message due by ``now`` (s, monotonic), at most MAX_BURST."""
        sent = 0
        while self._next <= now and sent < MAX_BURST:
            with self._lock:
                m = self.forger.next(term, now)
            if m.to is None and self.mode == "insider":
                key = Keys.written_by(self.keys.bcast, self.member)
            else:
                key = Keys.written_by(self.keys.inbox(m.to or self.forger.rng.choice(self.forger.members)), self.member)
            self.stats.mark(m.data)
            self._session.put(key, m.data)
            self.stats.forged[m.kind] += 1
            self.stats.expected[m.expect] += 1
            self._next += self.step
            sent += 1
        if self._next <= now:  # far behind: the rate restarts from now, not a flood to catch up
            self._next = now + self.step

    def close(self) -> None:
        try:
            self._sub.undeclare()
        finally:
            self._session.close()


class HostileStats:
    """What the forges of one run sent: by kind, and the refusals expected by reason (per put)."""

    def __init__(self) -> None:
        self.forged: Counter[str] = Counter()
        self.expected: Counter[str] = Counter()
        self.errors: list[str] = []  #: forges that stopped sending (a closed session), with why
        self._ours: deque[bytes] = deque()
        self._ours_set: set[bytes] = set()
        self._lock = threading.Lock()  # marked from the run's loop, looked up from Zenoh's threads

    @staticmethod
    def _digest(data: bytes) -> bytes:
        return hashlib.blake2b(data, digest_size=16).digest()

    def mark(self, data: bytes) -> None:
        """Remember a forge's own put (the last OURS_KEPT)."""
        d = self._digest(data)
        with self._lock:
            self._ours.append(d)
            self._ours_set.add(d)
            while len(self._ours) > OURS_KEPT:
                self._ours_set.discard(self._ours.popleft())

    def ours(self, data: bytes) -> bool:
        with self._lock:
            return self._digest(data) in self._ours_set

    def summary(self) -> dict:
        return {"forged": dict(sorted(self.forged.items())), "forged_total": sum(self.forged.values()),
                "expected": dict(sorted(self.expected.items())), "errors": self.errors}
