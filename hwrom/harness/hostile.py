"""Hostile traffic for the ``forge`` fault: forged, replayed, stale-term and malformed protocol messages.

A :class:`Forger` makes the bytes a compromised robot (``insider``: it holds one member's real
signing key) or an outsider (``outsider``: no key of the society, or another society's key) would
put on a society's shared protocol keys; it does no I/O (the simulated network and the real-process
harness carry what it makes). Each message it makes has a ``kind`` (what was forged) and the
refusal reason the receivers' :class:`hwrom_net.signing.Verifier` should give:

insider (signs with ``as_id``'s real key):

* ``award`` / ``cfp`` / ``elected``: a payload naming another member (``victim``) as its sender,
  correctly signed by ``as_id``: ``impersonation``;
* ``stale_term``: an ``elected`` under the victim's name with a term far behind or far ahead of
  the society's: ``impersonation`` (the signer is not the claimed leader);
* ``claim``: a header naming the victim as signer, signed with ``as_id``'s key: ``bad_signature``;
* ``replay``: a real envelope heard earlier, byte for byte: ``replay``;
* ``malformed``: the envelope's magic and then junk: ``bad_envelope``;
* ``own_ahead``: a leader claim under its own name, sealed by its robot's own signer (``own_seal``:
  the compromised process itself speaks, so the signature is good and the core must judge it), with
  a term far beyond the society's: the core's ``term_ahead``. Only where the caller can seal as the
  live robot (the sim); skipped otherwise.

outsider:

* ``unsigned``: a bare award (no envelope): ``unsigned``;
* ``foreign``: an award signed with a key of its own under a member's name: ``bad_signature``;
* ``unknown``: an award signed by an id the roster does not have: ``unknown_sender``;
* ``other_society``: an envelope of another society: ``other_society``;
* ``replay`` and ``malformed`` as above.

The insider never signs a fresh envelope under its own name: a newer incarnation of its id would
end its own robot's window (the verifier keeps one per robot), which is a compromised key's power
over its own robot, not a forgery; see docs/security.md.
"""

from __future__ import annotations

import itertools
import random
from collections import deque
from dataclasses import dataclass
from typing import Callable

from nacl.signing import SigningKey

from hwrom_net.signing import MAGIC, Signer
from schemas import Award, CallForProposals, Elected, Task, encode

MODES = ("insider", "outsider")
#: what each mode sends, in turn, and the refusal each should draw
EXPECTED = {
    "insider": {"award": "impersonation", "cfp": "impersonation", "elected": "impersonation",
                "stale_term": "impersonation", "claim": "bad_signature", "replay": "replay",
                "malformed": "bad_envelope", "own_ahead": "term_ahead"},
    "outsider": {"unsigned": "unsigned", "foreign": "bad_signature", "unknown": "unknown_sender",
                 "other_society": "other_society", "replay": "replay", "malformed": "bad_envelope"},
}
#: kinds a verifier passes by design (a good signature): the core refuses them (EXPECTED gives its reason)
CORE_JUDGED = frozenset({"own_ahead"})
CAPTURED = 64  #: real envelopes kept for replays (bounded memory)
#: s, how old a captured envelope must be before it is replayed: every receiver has had it by then (a replay
#: that overtook the original would make the original the one refused, which is not what is tested)
REPLAY_AGE_S = 0.1
FAR_AHEAD = 1000  #: a stale-term claim's term this far beyond the society's (or 0 when behind)


@dataclass(frozen=True)
class Forged:
    kind: str  #: what was forged (a key of EXPECTED[mode])
    expect: str  #: the refusal reason receivers should count
    data: bytes  #: the bytes to put
    to: str | None  #: an addressed message's receiver, None for a broadcast


class Forger:
    """Makes one hostile message at a time, in a seeded order; ``capture`` feeds it real envelopes to replay.

    ``society``: the society attacked; ``members``: its robot ids (victims and receivers);
    ``as_id``/``seed``: the insider's id and its real Ed25519 seed (32 bytes; insider mode only).

    Raises:
        ValueError: an unknown mode, an insider without a key, or no members.
    """

    def __init__(self, society: str, mode: str, members: list[str], rng: random.Random,
                 as_id: str | None = None, seed: bytes | None = None,
                 own_seal: Callable[[bytes], bytes] | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: one of {', '.join(MODES)}")
        if mode == "insider" and (as_id is None or seed is None):
            raise ValueError("an insider needs a member's id and its signing key")
        if not members:
            raise ValueError("no members to forge against")
        self.society, self.mode, self.members, self.rng = society, mode, sorted(members), rng
        self.as_id = as_id
        self._own_seal = own_seal if mode == "insider" else None
        # the insider's own key, under its own name for the header (a fresh incarnation is never used
        # on a valid own-name payload: see the module's docstring)
        self._insider = Signer(society, as_id, seed) if seed is not None and as_id is not None else None
        self._seed = seed
        own = self._own = SigningKey(bytes(rng.randrange(256) for _ in range(32))).encode()
        self._unknown = Signer(society, "mallory", own)
        self._other = Signer(f"{society}-other", self.members[0], own)
        self._captured: deque[tuple[float, bytes, str | None]] = deque(maxlen=CAPTURED)
        self._kinds = itertools.cycle([k for k in EXPECTED[mode] if k not in CORE_JUDGED or self._own_seal])
        self._n = itertools.count(1)

    def capture(self, envelope: bytes, to: str | None, now: float) -> None:
        """A real envelope seen on the wire at ``now`` (s, the caller's clock), kept for a later replay."""
        if envelope.startswith(MAGIC):
            self._captured.append((now, envelope, to))

    def _victim(self) -> str:
        others = [m for m in self.members if m != self.as_id]
        return self.rng.choice(others or self.members)

    def _payload(self, kind: str, victim: str, to: str, term: int) -> bytes:
        n = next(self._n)
        task = Task(id=f"forged-{n}", kind="visit", params={"x": 1.0, "y": 1.0})
        if kind in ("award", "unsigned", "foreign", "unknown", "other_society"):
            msg = Award(msg_id=f"{victim}:forged{n}", sender=victim, term=term, to=to, auction_id=f"forged-{n}",
                        task=task, price=0.0)
        elif kind == "cfp":
            msg = CallForProposals(msg_id=f"{victim}:forged{n}", sender=victim, term=term, auction_id=f"forged-{n}",
                                   items=(task,), deadline_s=0.2)
        else:  # elected, stale_term, claim: a leader claim
            if kind == "stale_term":
                term = max(0, term - 5) if n % 2 else term + FAR_AHEAD
            msg = Elected(msg_id=f"{victim}:forged{n}", sender=victim, term=term, score=1e9)
        return encode(msg)

    def next(self, term: int, now: float) -> Forged:
        """The next hostile message; ``term`` is the society's current term as the attacker heard it, ``now``
        (s) the clock of :meth:`capture`. A replay with nothing captured long enough ago becomes a malformed
        message."""
        kind = next(self._kinds)
        old = [(data, to) for t, data, to in self._captured if t <= now - REPLAY_AGE_S]
        if kind == "replay" and not old:
            kind = "malformed"
        expect = EXPECTED[self.mode][kind]
        if kind == "replay":
            data, to = self.rng.choice(old)
            return Forged(kind, expect, data, to)
        if kind == "malformed":
            junk = bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(0, 40)))
            return Forged(kind, expect, MAGIC + junk, self.rng.choice(self.members))
        if kind == "own_ahead":
            assert self._own_seal is not None and self.as_id is not None
            claim = Elected(msg_id=f"{self.as_id}:forged{next(self._n)}", sender=self.as_id, term=term + FAR_AHEAD,
                            score=1e9)
            return Forged(kind, expect, self._own_seal(encode(claim)), None)
        victim = self._victim()
        to = self.rng.choice([m for m in self.members if m != victim] or self.members)
        payload = self._payload(kind, victim, to, term)
        if kind == "unsigned":
            data = payload
        elif kind == "claim":
            assert self._seed is not None
            data = Signer(self.society, victim, self._seed).seal(payload)
        elif kind == "foreign":
            data = Signer(self.society, victim, self._own).seal(payload)
        elif kind == "unknown":
            data = self._unknown.seal(payload)
        elif kind == "other_society":
            data = self._other.seal(payload)
        else:
            assert self._insider is not None
            data = self._insider.seal(payload)
        return Forged(kind, expect, data, to if kind in ("award", "unsigned", "foreign", "unknown",
                                                         "other_society") else None)
