"""The forge fault: hostile traffic judged by the product's own Verifier, counted by reason (issue 24)."""

from __future__ import annotations

import pytest

from hwrom.cli.scenario import load
from hwrom.harness.hostile import CORE_JUDGED, EXPECTED, FAR_AHEAD
from hwrom.harness.nemesis import FaultSpec, Nemesis, NemesisError, load as load_nemesis
from hwrom.harness.sim import run_sim
from hwrom.harness.simsign import SimSigning
from schemas import Hello
from robot_agent.simnet import make_profile


@pytest.mark.parametrize("mode", ["insider", "outsider"])
def test_every_forged_kind_draws_its_refusal_from_the_real_verifier(mode):
    signing = SimSigning("soc", ["r1", "r2", "r3"], seed=4)
    try:
        signing.new_life("r2", 1)
        signing.new_life("r3", 1)
        real = signing.seal("r3", Hello(msg_id="r3:1", sender="r3", profile=make_profile("r3", "soc")))
        assert signing.open("r2", real, 0.0) is not None  # a robot's own message passes (and is captured)
        signing.new_life("r1", 1)
        forger = signing.forger(mode, "r1", seed=4)
        forger.capture(real, "r2", 0.0)
        seen = set()
        for _ in range(3 * len(EXPECTED[mode])):
            m = forger.next(term=3, now=1.0)
            seen.add(m.kind)
            before = dict(signing.refused)
            opened = signing.open("r2", m.data, 1.0, hostile=m.kind)
            grew = {k for k, v in signing.refused.items() if v != before.get(k, 0)}
            if m.kind in CORE_JUDGED:  # its own robot's good signature: the core must refuse the term
                assert opened.kind == "elected" and opened.sender == "r1" and opened.term == 3 + FAR_AHEAD
                assert grew == set()
            else:
                assert opened is None, m.kind
                assert grew == {f"refused.{m.expect}"}, (m.kind, grew)
        assert seen == set(EXPECTED[mode])
        assert signing.passed == {} and signing.legit_refused == {}
    finally:
        signing.close()


def test_the_forge_nemesis_in_the_sim_keeps_the_invariants_and_counts_refusals_by_reason():
    r = run_sim(load("visit"), load_nemesis("forge"), 3)
    assert r["finished"] and r["ok"], (r["states"], r["violation_details"])
    assert set(r["states"].values()) == {"done"}
    sec = r["security"]
    reasons = {reason for m in EXPECTED.values() for reason in m.values()}
    by_core = {EXPECTED["insider"][k] for k in CORE_JUDGED}
    assert set(sec["refused"]) == reasons - by_core, sec  # the verifiers' refusals
    assert by_core <= set(sec["core_refused"]) and sec["to_core"], sec  # the cores' (a good signature)
    assert set(sec["forged"]) == {k for m in EXPECTED.values() for k in m}
    assert sec["passed"] == {}, sec  # no hostile message got past a verifier
    assert sec["legit_refused"] == {}, sec  # and no robot's own message was refused
    assert sum(sec["forged"].values()) >= 300  # 2 x 20 a second for 10 s, less what fell after the tasks
    assert any(f["action"] == "forge" for f in r["fired"])


def test_a_forge_line_needs_its_mode_and_rate(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[fault]]\naction = "forge"\ntarget = "member"\nat_s = 1.0\nduration_s = 2.0\n')
    with pytest.raises(NemesisError, match="mode"):
        load_nemesis(bad)
    bad.write_text('[[fault]]\naction = "kill"\nmode = "insider"\nat_s = 1.0\n')
    with pytest.raises(NemesisError, match="forge"):
        load_nemesis(bad)
    bad.write_text('[[fault]]\naction = "forge"\nmode = "insider"\nrate_hz = 5.0\nat_s = 1.0\n')
    with pytest.raises(NemesisError, match="duration_s"):
        load_nemesis(bad)
