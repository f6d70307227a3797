"""The product's signing layer on the simulated network, and the ``forge`` fault's traffic on it.

When a nemesis has a ``forge`` line, the simulated society is secured: every robot life gets a
:class:`hwrom_net.signing.Signer` (its id's Ed25519 key, the life number as its incarnation) and a
:class:`hwrom_net.signing.Verifier` of its own over a roster signed by a throwaway society key
(written to a temporary directory, as a secured run's keystore holds it). Every delivery between
robots is sealed by the sender and opened by the receiver, so the same code that guards real
processes judges each message; what it refuses never reaches the core and is counted by reason
in one :class:`collections.Counter` (``refused.<reason>``). The client that submits tasks signs
as the tool ``cli``. Deliveries to clients are not verified (a client verifies nothing in the sim).

A forge at robot R sends :class:`hwrom.harness.hostile.Forger` traffic at ``rate_hz`` from the
simulated network, as an insider (R's real key) or an outsider; replays come from real envelopes
the network carried.
"""

from __future__ import annotations

import json
import logging
import random
import tempfile
from collections import Counter
from pathlib import Path

from nacl.signing import SigningKey

from hwrom_net.roster import roster_body
from hwrom_net.signing import Signer, Verifier
from schemas import decode, encode

from .hostile import CORE_JUDGED, Forger

TOOL = "cli"  #: the id the simulated client signs as (a tool: it speaks for clients, never for a member)


class SimSigning:
    """Keys, signers and verifiers of one simulated society; ``refused`` counts every refusal by reason."""

    def __init__(self, society: str, robots: list[str], seed: int) -> None:
        rng = random.Random(f"keys/{seed}")
        self.society = society
        self._dir = tempfile.TemporaryDirectory(prefix="hwrom-simkeys-")
        # hundreds of verifiers in one process would each log their first refusals; the counts say it all
        self._log, self._level = logging.getLogger("hwrom_net.signing"), logging.getLogger("hwrom_net.signing").level
        self._log.setLevel(logging.ERROR)
        root = Path(self._dir.name)
        society_key = SigningKey(rng.randbytes(32))
        self.seeds = {mid: rng.randbytes(32) for mid in [*robots, TOOL]}
        body = {"society": society, "version": 1, "revoked": [],
                "members": {mid: {"class": "tool" if mid == TOOL else "robot",
                                  "ed25519": SigningKey(s).verify_key.encode().hex()}
                            for mid, s in self.seeds.items()}}
        self.roster = root / "roster.json"
        self.roster.write_text(json.dumps({"body": body,
                                           "signature": society_key.sign(roster_body(body)).signature.hex()}))
        self.pub = root / "society.pub"
        self.pub.write_text(society_key.verify_key.encode().hex())
        self.refused: Counter[str] = Counter()
        self.signers: dict[str, Signer] = {TOOL: Signer(society, TOOL, self.seeds[TOOL], incarnation=1)}
        self.verifiers: dict[str, Verifier] = {}
        self.forgers: list[Forger] = []
        self.forged: Counter[str] = Counter()  #: hostile messages sent, by kind
        self.expected: Counter[str] = Counter()  #: the refusals they should draw, by reason
        #: hostile messages a verifier let through, by kind: a forgery here is a defect of the signing layer;
        #: a replay here reached a receiver whose windows never saw it (a robot started since), and its core judged it
        self.passed: Counter[str] = Counter()
        self._last: tuple[str, object, bytes] | None = None
        self.to_core: Counter[str] = Counter()  #: hostile messages with a good signature, for the core to refuse
        self.legit_refused: Counter[str] = Counter()  #: robots' own messages refused, by reason (0 when all is well)

    def close(self) -> None:
        self._log.setLevel(self._level)
        self._dir.cleanup()

    def new_life(self, robot: str, life: int) -> None:
        """A robot (re)started: a new incarnation signs, and a fresh verifier (a new process) opens."""
        self.signers[robot] = Signer(self.society, robot, self.seeds[robot], incarnation=life)
        self.verifiers[robot] = Verifier(self.society, self.roster, self.pub, self.refused)

    def seal(self, sender: str, msg) -> bytes:
        """The envelope of one put: a broadcast is delivered to each robot in turn, sealed once (one
        counter for all its receivers, as one Zenoh put is)."""
        if self._last is not None and self._last[0] == sender and self._last[1] is msg:
            return self._last[2]
        data = self.signers[sender if sender in self.verifiers else TOOL].seal(encode(msg))
        self._last = (sender, msg, data)
        return data

    def open(self, to: str, data: bytes, now: float, hostile: str | None = None):
        """The message ``to`` would hand its core at ``now`` (s simulated), or None (refused and counted);
        ``hostile``: the forged kind (None: a robot's own message, which the forgers may replay later)."""
        before = dict(self.refused) if hostile is None else None
        payload = self.verifiers[to].open(data)
        if payload is None:
            if before is not None:  # a robot's own message refused: the reason is the one just counted
                self.legit_refused.update({k.removeprefix("refused."): v - before.get(k, 0)
                                           for k, v in self.refused.items() if v != before.get(k, 0)})
            return None
        if hostile in CORE_JUDGED:
            self.to_core[hostile] += 1
        elif hostile is not None:
            self.passed[hostile] += 1
        else:
            for f in self.forgers:
                f.capture(data, to, now)
        try:
            return decode(payload)
        except ValueError:
            self.refused["malformed"] += 1  # the core's own count for bytes that are not a message
            return None

    def forger(self, mode: str, robot: str, seed: int) -> Forger:
        """A forger as ``mode`` aimed at ``robot`` (an insider holds that robot's real key)."""
        rng = random.Random(f"forge/{seed}/{mode}/{robot}/{len(self.forgers)}")
        members = sorted(m for m in self.seeds if m != TOOL)
        f = Forger(self.society, mode, members, rng, as_id=robot if mode == "insider" else None,
                   seed=self.seeds[robot] if mode == "insider" else None,
                   own_seal=lambda data: self.signers[robot].seal(data))  # its live life's signer
        self.forgers.append(f)
        return f

    def summary(self, cores: dict | None = None) -> dict:
        """Refusals by reason; ``cores``: robot -> its core's counters (the core's own ``refused.<why>``)."""
        core: Counter[str] = Counter()
        for stats in (cores or {}).values():
            core.update({k.removeprefix("refused."): v for k, v in stats.items() if k.startswith("refused.")})
        refused = {k.removeprefix("refused."): v for k, v in sorted(self.refused.items()) if k.startswith("refused.")}
        return {"refused": refused, "refused_total": sum(refused.values()), "malformed": self.refused["malformed"],
                "forged": dict(sorted(self.forged.items())), "expected": dict(sorted(self.expected.items())),
                "passed": dict(sorted(self.passed.items())), "to_core": dict(sorted(self.to_core.items())), "legit_refused": dict(sorted(self.legit_refused.items())), "core_refused": dict(sorted(core.items()))}
