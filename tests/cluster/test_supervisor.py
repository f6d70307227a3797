"""The one supervisor: restart policies, backoff, health, depends_on, stops; with tiny real processes."""

from __future__ import annotations

import signal
import time

import psutil
import pytest

from hwrom.cli.procs import ProcessGroup
from hwrom.cli.supervisor import Backoff, HealthCheck, RestartPolicy, Spec, Supervisor, kill_leftovers, same_process

from ..conftest import wait_until

FAST = Backoff(initial_s=0.05, factor=2.0, max_s=0.2, reset_after_s=60)


def ticking(sup: Supervisor, predicate, timeout_s: float = 20.0) -> bool:
    def step() -> bool:
        sup.tick()
        return predicate()
    return wait_until(step, timeout_s, poll_s=0.05)


@pytest.mark.parametrize("text, mode, retries", [("no", "no", None), ("always", "always", None),
                                                  ("on-failure", "on-failure", None), ("on-failure:3", "on-failure", 3)])
def test_policies_parse(text, mode, retries):
    p = RestartPolicy.parse(text)
    assert (p.mode, p.max_retries) == (mode, retries) and str(p) == text


@pytest.mark.parametrize("text", ["sometimes", "always:2", "on-failure:x", "no:1", ""])
def test_bad_policies_are_refused(text):
    with pytest.raises(ValueError, match="restart policy"):
        RestartPolicy.parse(text)


def test_policy_decisions():
    assert not RestartPolicy.parse("no").wants_restart(1, False, 1)
    assert RestartPolicy.parse("always").wants_restart(0, False, 0)
    of = RestartPolicy.parse("on-failure:2")
    assert not of.wants_restart(0, False, 0)  # a clean exit is not a failure
    assert of.wants_restart(1, False, 2) and not of.wants_restart(1, False, 3)
    assert of.wants_restart(0, True, 1)  # unhealthy counts as a failure


def test_backoff_grows_and_is_capped():
    b = Backoff(initial_s=0.5, factor=2, max_s=3)
    assert [b.delay(k) for k in (1, 2, 3, 4, 9)] == [0.5, 1.0, 2.0, 3.0, 3.0]


def test_on_failure_n_restarts_n_times_then_gives_up(tmp_path, monkeypatch):
    count = tmp_path / "count"
    with Supervisor(tmp_path) as sup:
        rep = sup.add(Spec("crash", ["tests.cluster.fake_proc", "exit", "3"], env={"FAKE_COUNT_FILE": str(count)},
                           restart=RestartPolicy.parse("on-failure:2"), backoff=FAST))
        assert ticking(sup, lambda: rep.state == "exited" and rep.restarts == 2)
        for _ in range(10):  # and it stays down
            sup.tick()
            time.sleep(0.05)
        assert rep.restarts == 2 and rep.exit_code == 3
    assert len(count.read_text().split()) == 3


def test_always_restarts_a_clean_exit_and_no_does_not(tmp_path):
    with Supervisor(tmp_path) as sup:
        again = sup.add(Spec("again", ["tests.cluster.fake_proc", "exit", "0"], restart=RestartPolicy.parse("always"),
                             backoff=FAST))
        once = sup.add(Spec("once", ["tests.cluster.fake_proc", "exit", "0"], backoff=FAST))
        assert ticking(sup, lambda: again.restarts >= 2)
        assert once.state == "exited" and once.restarts == 0


def test_a_user_stop_is_not_undone_and_start_brings_it_back(tmp_path):
    with Supervisor(tmp_path) as sup:
        count = tmp_path / "count"
        rep = sup.add(Spec("svc", ["tests.cluster.fake_proc", "sleep"], restart=RestartPolicy.parse("always"),
                           backoff=FAST, env={"FAKE_COUNT_FILE": str(count)}))
        assert ticking(sup, lambda: count.is_file() and str(rep.pid) in count.read_text())
        first = rep.pid
        assert sup.stop("svc") == 0 and rep.state == "stopped"
        for _ in range(10):
            sup.tick()
            time.sleep(0.02)
        assert not rep.alive()
        sup.start("svc")
        assert rep.alive() and rep.pid != first and rep.name == "svc"


def test_unhealthy_replica_is_killed_and_restarted(tmp_path):
    with Supervisor(tmp_path) as sup:
        rep = sup.add(Spec("sick", ["tests.cluster.fake_proc", "sleep"], restart=RestartPolicy.parse("on-failure"),
                           backoff=FAST, health=HealthCheck(interval_s=0.2, retries=2, start_period_s=0)))
        assert ticking(sup, rep.alive)
        first = rep.pid
        sup.report_health("sick", False)
        assert rep.health == "starting"  # one bad probe is not enough
        sup.report_health("sick", False)
        assert rep.health == "unhealthy"
        assert ticking(sup, lambda: rep.alive() and rep.pid != first)
        assert rep.restarts == 1 and rep.health == "starting"


def test_probes_during_the_start_period_do_not_count(tmp_path):
    with Supervisor(tmp_path) as sup:
        rep = sup.add(Spec("slow", ["tests.cluster.fake_proc", "sleep"],
                           health=HealthCheck(interval_s=0.2, retries=1, start_period_s=600)), start=True)
        for _ in range(5):
            sup.report_health("slow", False)
        assert rep.health == "starting"
        sup.report_health("slow", True)
        sup.report_health("slow", False)  # once healthy, the start period is over
        assert rep.health == "unhealthy"


def test_depends_on_healthy_waits_for_health(tmp_path):
    with Supervisor(tmp_path) as sup:
        base = sup.add(Spec("base", ["tests.cluster.fake_proc", "sleep"], health=HealthCheck(start_period_s=0)))
        top = sup.add(Spec("top", ["tests.cluster.fake_proc", "sleep"], depends_on={"base": "healthy"}))
        after = sup.add(Spec("after", ["tests.cluster.fake_proc", "sleep"], depends_on={"base": "started"}))
        assert ticking(sup, lambda: base.alive() and after.alive())
        for _ in range(5):
            sup.tick()
        assert top.state == "created" and not top.alive()
        sup.report_health("base", True)
        assert ticking(sup, top.alive)


def test_stop_all_and_leftovers_leave_no_process(tmp_path):
    sup = Supervisor(tmp_path, grace_s=2.0, new_session=True)
    reps = [sup.add(Spec(f"s{i}", ["tests.cluster.fake_proc", "sleep"]), start=True) for i in range(3)]
    rows = [r.row() for r in reps]
    try:
        assert all(same_process(r["pid"], r["create_time"]) for r in rows)
        assert sorted(kill_leftovers(rows, grace_s=2.0)) == sorted(r["pid"] for r in rows)
        assert not any(same_process(r["pid"], r["create_time"]) for r in rows)
        assert kill_leftovers(rows) == []  # a pid is never signalled twice, nor a reused one
    finally:
        codes = sup.stop_all()
    assert set(codes) == {"s0", "s1", "s2"}


def test_process_group_keeps_its_api(tmp_path):
    with ProcessGroup(tmp_path, grace_s=2.0) as group:
        p = group.spawn("one", ["tests.cluster.fake_proc", "exit", "4"])
        assert p.log_path == tmp_path / "one.log" and p.popen.pid > 0
        assert wait_until(lambda: bool(group.exited()), 20)
        q = group.spawn("two", ["tests.cluster.fake_proc", "sleep"], env={"FAKE_COUNT_FILE": str(tmp_path / "c")})
        assert wait_until(lambda: (tmp_path / "c").is_file(), 20)
        assert [x.name for x in group.procs] == ["one", "two"]
        codes = group.stop_all()
    assert codes == {"one": 4, "two": 0} and q.popen.returncode == 0


def test_process_group_starts_a_killed_child_again(tmp_path):
    """The end of a chaos kill that lasts: the same child, command line and log, a new pid. Before, the
    run spawned it anew under its taken name and the robot never came back (`replica 'r04' exists`)."""
    count = tmp_path / "c"
    with ProcessGroup(tmp_path, grace_s=2.0) as group:
        p = group.spawn("r01", ["tests.cluster.fake_proc", "sleep"], env={"FAKE_COUNT_FILE": str(count)})
        assert wait_until(lambda: count.is_file(), 20)
        with pytest.raises(ValueError, match="still running"):
            group.start_again("r01")
        old = p.popen.pid
        group.stop(p, signal.SIGKILL)
        assert wait_until(lambda: p.popen.poll() is not None, 20)
        again = group.start_again("r01")
        assert again is p and again.popen.pid != old and again.restarts == 1
        assert wait_until(lambda: len(count.read_text().split()) == 2, 20)
        assert [x.name for x in group.procs] == ["r01"]
        codes = group.stop_all()
    assert codes == {"r01": 0}
    assert (tmp_path / "r01.log").read_text().count("start r01") == 2


def test_a_paused_replica_is_not_killed_by_its_health_check_and_resumes_as_the_same_process(tmp_path):
    with Supervisor(tmp_path) as sup:
        count = tmp_path / "count"
        rep = sup.add(Spec("frozen", ["tests.cluster.fake_proc", "sleep"], restart=RestartPolicy.parse("on-failure"),
                           env={"FAKE_COUNT_FILE": str(count)}, backoff=FAST,
                           health=HealthCheck(interval_s=0.2, retries=2, start_period_s=0)), start=True)
        assert wait_until(lambda: count.exists() and count.read_text().strip() == str(rep.pid), 20)  # it is up
        sup.report_health("frozen", True)
        pid = rep.pid
        sup.pause("frozen")
        assert wait_until(lambda: psutil.Process(pid).status() == psutil.STATUS_STOPPED, 5)
        assert rep.row()["paused"] is True
        for _ in range(5):  # a frozen robot answers no probe
            sup.report_health("frozen", False)
            sup.tick()
        assert rep.alive() and rep.pid == pid and rep.health == "healthy" and rep.restarts == 0
        sup.resume("frozen")
        assert wait_until(lambda: psutil.Process(pid).status() != psutil.STATUS_STOPPED, 5)
        assert rep.pid == pid and not rep.paused and rep.health == "starting"
        sup.pause("frozen")
        exit_codes = sup.stop_all()  # a paused replica still stops on SIGTERM, not only after the grace's SIGKILL
        assert exit_codes["frozen"] == 0


def test_kill_is_a_crash_its_restart_policy_answers(tmp_path):
    with Supervisor(tmp_path) as sup:
        count = tmp_path / "count"
        rep = sup.add(Spec("victim", ["tests.cluster.fake_proc", "sleep"], restart=RestartPolicy.parse("on-failure"),
                           env={"FAKE_COUNT_FILE": str(count)}, backoff=FAST), start=True)
        kept = sup.add(Spec("kept", ["tests.cluster.fake_proc", "sleep"], backoff=FAST), start=True)  # policy no
        assert wait_until(lambda: count.exists() and count.read_text().split() == [str(rep.pid)], 20)
        old = rep.pid
        sup.kill("victim")
        assert ticking(sup, lambda: rep.restarts == 1 and rep.alive())
        assert rep.pid != old and not psutil.pid_exists(old) and rep.want_running
        sup.kill("kept")
        assert ticking(sup, lambda: kept.state == "exited")
        assert kept.exit_code == -signal.SIGKILL and kept.restarts == 0
