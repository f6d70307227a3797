"""``hwrom bench ...``: options parsed here, drivers in the ``bench`` package; numbers printed and written as JSON."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from .common import err

app = typer.Typer(help="Benchmarks: print numbers and write JSON.", no_args_is_help=True)


def _counts(raw: str) -> list[int]:
    try:
        counts = [int(x) for x in raw.split(",") if x.strip()]
    except ValueError:
        raise typer.BadParameter(f"{raw!r}: expected comma-separated integers", param_hint="--robots") from None
    if not counts or any(c < 1 or c > 5000 for c in counts):
        raise typer.BadParameter(f"{raw!r}: counts must be 1..5000", param_hint="--robots")
    return counts


def _wide() -> Console:
    """stderr for tables: a terminal's own width; in a pipe wide enough that no figure is cut."""
    return err if err.is_terminal else Console(stderr=True, width=240)


def _emit(name: str, result: dict, as_json: bool, out: Path | None, columns: list[str]) -> None:
    table = Table(title=f"hwrom bench {name}")
    table.add_column("robots")
    for c in columns:
        table.add_column(c)
    for n, row in result["robots"].items():
        table.add_row(str(n), *(str(row.get(c)) for c in columns))
    _wide().print(table)
    _write(name, result, as_json, out)


def _commit() -> str | None:
    """The checkout's commit (with ``+dirty`` when it has changes), or None outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def _write(name: str, result: dict, as_json: bool, out: Path | None) -> None:
    """The result, stamped with the benchmark, time, host and Python, to ``out`` (default
    ``bench-results/<name>.json``), and to stdout with ``--json``."""
    result = {"benchmark": name, "at": datetime.now(timezone.utc).isoformat(), "host": platform.node(),
              "python": platform.python_version(), "commit": _commit(), "cpus": os.cpu_count(), **result}
    path = out or Path("bench-results") / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    err.print(f"written {path}")
    if as_json:
        print(json.dumps(result, indent=2))


def _effect_lines(what: str, ratio: str, effect: dict) -> None:
    """One line per N and overall of a with/without comparison (:func:`hwrom.bench.viewer_arm.viewer_effect`)."""
    for n, e in {**effect["per_n"], "all": effect["overall"]}.items():
        verdict = "met" if e["within_goal"] else "NOT met" if e["within_goal"] is False else "n/a"
        err.print(f"{what}, N={n}: median {ratio} = {e['ratio']} (repeats {e['ratio_min']}..{e['ratio_max']}, "
                  f"{e['pairs']} pairs, {e['pairs_failed']} failed; floor {e['floor_ratio']}, vs floor "
                  f"{e['vs_floor']}); goal <= {e['goal']}: {verdict}", highlight=False, soft_wrap=True)


@app.command()
def auction(
    robots: Annotated[str, typer.Option("--robots", help="Comma-separated robot counts")] = "10,30,60",
    rounds: Annotated[int, typer.Option("--rounds", min=5, max=100_000, help="Recorded rounds per run")] = 200,
    warmup: Annotated[int, typer.Option("--warmup", min=0, max=10_000, help="Unrecorded rounds first")] = 20,
    repeats: Annotated[int, typer.Option("--repeats", min=1, max=100, help="Fresh runs per count")] = 3,
    routers: Annotated[int, typer.Option("--routers", min=1, max=2,
                                         help="2: also run each count with the bidders behind a second router")] = 1,
    viewer: Annotated[bool, typer.Option("--viewer", help="Run each repeat twice, interleaved: without and with a "
                                         "live `hwrom view` attached (and one SSE reader); report with / without")]
    = False,
    secure: Annotated[bool, typer.Option("--secure", help="Run each repeat twice, interleaved: plain and secured "
                                         "(mutual TLS, access control, signed messages); report secured / plain")]
    = False,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/auction.json)")] = None,
) -> None:
    """One auction round between real robot processes (call out -> award published), interleaved with
    the raw Zenoh floor in the same run (ratio = median / floor median, target <= 2)."""
    from hwrom.bench.auction import run_auction_bench

    if viewer and routers != 1:
        raise typer.BadParameter("--viewer runs through one router: drop --routers 2", param_hint="--viewer")
    if secure and (routers != 1 or viewer):
        raise typer.BadParameter("--secure compares one thing through one router: drop --routers 2 and --viewer",
                                 param_hint="--secure")
    result = run_auction_bench(_counts(robots), rounds=rounds, warmup=warmup, repeats=repeats, routers=routers,
                               viewer=viewer, secure=secure)
    columns = ["median_ms", "p99_ms", "rounds", "at_deadline", "floor_median_ms", "floor_missed", "ratio",
               "ratio_min", "ratio_max", "target", "failed_runs"]
    _emit("auction", result, as_json, out, columns + (["vs_one_router"] if routers == 2 else [])
          + (["vs_without"] if viewer else []) + (["vs_plain"] if secure else []))
    if secure:
        _effect_lines("secured", "secured / plain", result["secure"])
    if viewer:
        for n, e in {**result["viewer"]["per_n"], "all": result["viewer"]["overall"]}.items():
            err.print(f"viewer, N={n}: median with / without = {e['ratio']} (repeats {e['ratio_min']}..{e['ratio_max']}, "
                      f"{e['pairs']} pairs, {e['pairs_failed']} failed; floor {e['floor_ratio']}, vs floor {e['vs_floor']}); goal <= "
                      f"{e['goal']}: {'met' if e['within_goal'] else 'NOT met' if e['within_goal'] is False else 'n/a'}",
                      highlight=False, soft_wrap=True)


@app.command()
def startup(
    robots: Annotated[str, typer.Option("--robots", help="Comma-separated process counts (<= 200)")] = "1,20,100",
    secure: Annotated[bool, typer.Option("--secure", help="Also start each N's robots secured (mutual TLS, access "
                                         "control, signing), interleaved with plain ones: join delta in ms")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/startup.json)")] = None,
) -> None:
    """A robot process's memory and time from spawn to joined, started by exec and forked from the fork
    server, beside a bare Zenoh client started in the same run (targets: <= 45 MB RSS, <= 300 ms to join),
    and the robot's assignment solver beside scipy and lap."""
    from hwrom.bench.startup import report_lines, run_startup_bench

    counts = _counts(robots)
    if any(n > 200 for n in counts):
        raise typer.BadParameter(f"{robots!r}: at most 200 processes", param_hint="--robots")
    result = run_startup_bench(counts, secure=secure)
    _emit("startup", result, as_json, out, ["rss_mb", "bare_rss_mb", "pss_mb", "uss_mb", "fork_pss_mb",
                                             "fork_uss_mb", "joined_ms", "bare_joined_ms", "fork_joined_ms",
                                             "per_process_ms", "bare_per_process_ms", "fork_per_process_ms",
                                             "fork_threads", "rss_met", "joined_met"])
    for line in report_lines(result):
        err.print(line, soft_wrap=True)


@app.command()
def scale(
    robots: Annotated[str, typer.Option("--robots", help="Comma-separated robot process counts (<= 1000)")] = "100,300",
    seed: Annotated[int, typer.Option("--seed", help="Scenario seed")] = 0,
    spawn: Annotated[str | None, typer.Option("--spawn", help="fork or exec (default: fork where it works)")] = None,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where each run's directory goes")] = Path("runs"),
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/scale.json)")] = None,
) -> None:
    """N robot processes and one world join one society and sweep an area sized to N: join p50/p99 from one
    common start, formation, messages per subtask, PSS/USS per robot, the harness's CPU, the world's pace."""
    from hwrom.bench.scale import run_scale_bench

    counts = _counts(robots)
    if any(n > 1000 for n in counts):
        raise typer.BadParameter(f"{robots!r}: at most 1000 robots", param_hint="--robots")
    if spawn not in (None, "fork", "exec"):
        raise typer.BadParameter(f"{spawn!r}: expected fork or exec", param_hint="--spawn")
    result = run_scale_bench(counts, runs_dir, seed=seed, spawn=spawn)
    _emit("scale", result, as_json, out, ["result", "joined", "join_p50_ms", "join_p99_ms", "formation_ms",
                                           "makespan_s", "subtasks", "messages_per_subtask", "pss_mb_median",
                                           "uss_mb_median", "harness_cpu_per_s", "world_rtf", "duration_s"])


@app.command()
def world(
    robots: Annotated[str, typer.Option("--robots", help="Comma-separated robot counts")] = "100,1000",
    seconds: Annotated[float, typer.Option("--seconds", min=0.5, max=600, help="Simulated seconds per count")] = 5.0,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/world.json)")] = None,
) -> None:
    """Real-time factor of the world server: 60 Hz physics, 20 Hz sensing with rays, scripted commands."""
    from world_server.bench import report_lines, run_world_bench

    result = run_world_bench(_counts(robots), sim_seconds=seconds)
    _emit("world", result, as_json, out, ["real_time_factor", "real_time_factor_cpu", "target_real_time_factor",
                                          "target_met", "ticks_over_target", "sensing_shard_real_time_factor",
                                          "physics_ms_per_step", "sense_ms_per_tick"])
    for line in report_lines(result):
        err.print(line, soft_wrap=True)


@app.command()
def formation(
    robots: Annotated[str, typer.Option("--robots", help="Comma-separated robot process counts (<= 100)")] = "10,50,100",
    sim_robots: Annotated[str, typer.Option("--sim-robots", help="Comma-separated simulated robot counts")] = "10,100,1000",
    rounds: Annotated[int, typer.Option("--rounds", min=1, max=10_000, help="Timed rounds per process count")] = 20,
    sim_rounds: Annotated[int, typer.Option("--sim-rounds", min=1, max=1000,
                                            help="Rounds per simulated count (2 at >= 500 robots)")] = 5,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/formation.json)")] = None,
) -> None:
    """Formation latency of a 3-level organisation (submit -> every leaf confirmed): real robot
    processes beside the Zenoh floor, and the same core on the simulated network."""
    from hwrom.bench.formation import run_formation_bench

    real = _counts(robots)
    if any(n > 100 for n in real):
        raise typer.BadParameter(f"{robots!r}: at most 100 robot processes", param_hint="--robots")
    result = run_formation_bench(real, _counts(sim_robots), rounds=rounds, seed=seed, sim_rounds_n=sim_rounds)
    _emit("formation", result, False, out, ["levels", "median_ms", "p99_ms", "rounds", "floor_median_ms",
                                             "ratio_per_level", "goal_ms", "meets_goal"])
    sim_table = Table(title="hwrom bench formation (simulated network, simulated ms: delays + each robot's "
                            "measured CPU)")
    sim_cols = ("levels", "median_ms", "p99_ms", "delay_only_median_ms", "rounds", "messages_per_subtask",
                "declines_per_round")
    for c in ("robots", *sim_cols):
        sim_table.add_column(c)
    for n, row in result["sim"]["robots"].items():
        sim_table.add_row(n, *(str(row.get(c)) for c in sim_cols))
    _wide().print(sim_table)
    err.print(f"simulated: {result['sim'].get('delay_model', '')}", soft_wrap=True)
    for n, row in result["robots"].items():
        if row.get("goal_ms") is not None:
            verdict = "met" if row["meets_goal"] else f"NOT met, by {row['median_ms'] - row['goal_ms']:.1f} ms"
            err.print(f"{row['levels']}-level organisation of {n} processes: median {row['median_ms']} ms, "
                      f"goal < {row['goal_ms']:g} ms: {verdict}")
    if as_json:
        print(json.dumps(result, indent=2))


@app.command()
def quality(
    instances: Annotated[int, typer.Option("--instances", min=1, max=10_000, help="Instances per class")] = 50,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    realised: Annotated[int, typer.Option("--realised", min=0, max=1000,
                                          help="Instances of the realised-cost class (physics drives; 0: skip)")] = 10,
    message_robots: Annotated[str, typer.Option("--message-robots",
                                                help="Comma-separated N for messages per subtask (simulated)")]
        = "10,20,50,100,1000",
    breakdown: Annotated[bool, typer.Option("--breakdown/--no-breakdown",
                                            help="Also run the hierarchy under each rule of the core")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/quality.json)")] = None,
) -> None:
    """Allocation quality: the core's awards against the optimal assignment (single level, whole
    hierarchy, and scored on realised physics travel times) and a sequential single-item auction
    baseline; messages per subtask against N."""
    from hwrom.bench.quality import run_quality_bench

    result = run_quality_bench(instances=instances, seed=seed, realised_instances=realised,
                               message_counts=tuple(_counts(message_robots)), with_breakdown=breakdown)
    table = Table(title="hwrom bench quality (price / optimum)")
    for c in ("class", "instances", "mean", "worst", "baseline mean", "baseline worst", "target"):
        table.add_column(c)
    for name, row in result["classes"].items():
        b = row["baseline"]
        table.add_row(name, str(row["instances"]), str(row["ratio_mean"]), str(row["ratio_worst"]),
                      str(b["ratio_mean"]), str(b["ratio_worst"]), str(row["target"]))
    _wide().print(table)
    if "realised" in result["classes"]:
        r = result["classes"]["realised"]
        e = r["cost_model_error"]
        err.print(f"realised class: awards and optimum scored on the travel times robots needed in the physics "
                  f"({r['drives']} drives, {r['cut_drives']} cut); cost model error (predicted - realised) / "
                  f"realised: mean {e['mean']}, mean |.| {e['mean_abs']}, p5 {e['p5']}, p95 {e['p95']}, "
                  f"worst {e['worst_under']}", soft_wrap=True)
    if result["breakdown"]:
        parts = Table(title="the hierarchy under each rule (same instances; the last row is what ships)")
        for c in ("rules", "mean", "worst", "over 1.10", "declines", "proposals / leaf", "sim ms", "goal met"):
            parts.add_column(c)
        for row in result["breakdown"]:
            parts.add_row(row["rules"], str(row["ratio_mean"]), str(row["ratio_worst"]),
                          str(row["instances_over_target"]), str(row["declines_mean"]), str(row["proposals_per_leaf"]),
                          str(row["formation_sim_ms_median"]), "yes" if row["meets_goal"] else "no")
        _wide().print(parts)
    msg_table = Table(title="messages per allocated subtask during formation (simulated network)")
    for c in ("robots", "messages_per_subtask", "goal", "one round per subtask (N + 4)", "deliveries_per_subtask",
              "subtasks"):
        msg_table.add_column(c)
    for row in result["messages_per_subtask"]:
        msg_table.add_row(str(row["robots"]), str(row["messages_per_subtask"]), f"<= {row['goal']:g}",
                          str(row["one_round_per_subtask"]), str(row["deliveries_per_subtask"]), str(row["subtasks"]))
    _wide().print(msg_table)
    _write("quality", result, as_json, out)


@app.command()
def recovery(
    trials: Annotated[int, typer.Option("--trials", min=1, max=1000, help="Trials per measure (fresh runs)")] = 10,
    measures: Annotated[str, typer.Option("--measures", help="Comma-separated measures (default: all)")] = "",
    floor_per_trial: Annotated[int, typer.Option("--floor-per-trial", min=0, max=100,
                                                 help="Liveliness-floor samples before each trial")] = 3,
    seed: Annotated[int, typer.Option("--seed", help="First seed (spawn poses and the nemesis's picks)")] = 1,
    scenarios: Annotated[bool, typer.Option("--scenarios", help="Instead: the built-in scenarios, fault-free "
                                            "and under one fault every --every-s, makespans compared")] = False,
    scenario_names: Annotated[str, typer.Option("--scenario-names", help="--scenarios: which")] = "pursuit,sweep",
    scenario_runs: Annotated[int, typer.Option("--scenario-runs", min=1, max=1000,
                                               help="--scenarios: seeded runs of each (each twice)")] = 2,
    scenario_robots: Annotated[int | None, typer.Option("--scenario-robots", min=1, max=1000,
                                                        help="--scenarios: robots (default: the scenario's)")] = None,
    every_s: Annotated[float, typer.Option("--every-s", min=1.0, help="--scenarios: one fault every, s")] = 10.0,
    secure: Annotated[bool, typer.Option("--secure", help="Run every trial also secured (same seed, interleaved): "
                                         "recovery and detection deltas in ms")] = False,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where the runs' directories go")]
    = Path("runs") / "bench-recovery",
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/recovery.json, "
                                             "recovery-scenarios.json with --scenarios)")] = None,
) -> None:
    """Time to recover from a fault on real processes (SIGKILL or SIGSTOP of a team leader, the society
    leader, a member), median and p99 beside the liveliness floor of the same run; or (--scenarios)
    pursuit and sweep under one fault every 10 s against fault-free runs of the same seeds."""
    from hwrom.bench import recovery_bench as rb

    def say(line: str) -> None:
        err.print(line, highlight=False, soft_wrap=True)

    if scenarios and secure:
        raise typer.BadParameter("--secure compares the trials, not --scenarios", param_hint="--secure")
    if scenarios:
        names = tuple(n.strip() for n in scenario_names.split(",") if n.strip())
        result = rb.run_scenarios(names, runs=scenario_runs, seed=seed, robots=scenario_robots, every_s=every_s,
                                  runs_dir=runs_dir, say=say)
        table = Table(title=f"hwrom bench recovery --scenarios (one fault every {every_s:g} s)")
        for c in ("scenario", "robots", "runs", "fault-free ok", "faulted ok", "makespan ratio median", "max",
                  "target", "over target", "violations (faulted)", "violations (fault-free)"):
            table.add_column(c)
        for name, row in result["scenarios"].items():
            table.add_row(name, str(row["robots"]), str(row["runs"]), str(row["fault_free_ok"]),
                          str(row["faulted_ok"]), str(row["makespan_ratio_median"]), str(row["makespan_ratio_max"]),
                          f"<= {row['target_ratio']:g}", str(row["over_target"]),
                          str(sum(row["violations_faulted"].values())), str(sum(row["violations_fault_free"].values())))
        name = "recovery-scenarios"
    else:
        chosen = tuple(m.strip() for m in measures.split(",") if m.strip()) or rb.MEASURE_NAMES
        try:
            result = rb.run_recovery_bench(trials, chosen, floor_per_trial, seed, runs_dir, say, secure=secure)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--measures") from None
        table = Table(title=f"hwrom bench recovery ({trials} trials each; ms from the fault to recovered)")
        for c in ("measure", "target ms", "median ms", "p99 ms", "detect median ms", "floor median ms", "faults",
                  "missed deadline", "not recovered", "runs not ok", "violations"):
            table.add_column(c)
        fl = result["floor"]
        for mname, row in result["measures"].items():
            table.add_row(mname, f"< {row['target_ms']:g}", str(row["median_ms"]), str(row["p99_ms"]),
                          str(row["detect_median_ms"]), str(fl["median_ms"]), f"{row['faults']}/{row['trials']}",
                          str(row["missed_deadline"]), str(row["not_recovered"]), str(row["runs_not_ok"]),
                          str(sum(row["violations"].values())))
        for mname, e in result.get("secure", {}).items():
            sec = result["measures_secured"][mname]
            table.add_row(f"{mname} secured", f"< {sec['target_ms']:g}", str(sec["median_ms"]), str(sec["p99_ms"]),
                          str(sec["detect_median_ms"]), str(fl["median_ms"]), f"{sec['faults']}/{sec['trials']}",
                          str(sec["missed_deadline"]), str(sec["not_recovered"]), str(sec["runs_not_ok"]),
                          str(e["violations_secured"]))
        name = "recovery"
    _wide().print(table)
    if not scenarios:
        fl = result["floor"]
        err.print(f"liveliness floor (SIGKILL of a bare Zenoh client -> its token gone at a subscriber): median "
                  f"{fl['median_ms']} ms, p99 {fl['p99_ms']} ms over {fl['n']} samples ({fl['missed']} not seen)",
                  highlight=False, soft_wrap=True)
        for mname, e in result.get("secure", {}).items():
            err.print(f"secured {mname}: recover median {e['recover_median_ms_secured']} ms vs plain "
                      f"{e['recover_median_ms_plain']} ms ({e['recover_delta_ms']} ms, x{e['recover_ratio']}), detect "
                      f"{e['detect_delta_ms']} ms; refused {e['refused_secured'] or 'nothing'}",
                      highlight=False, soft_wrap=True)
    _write(name, result, as_json, out)


@app.command()
def capture(
    scenario: Annotated[str, typer.Option("--scenario", "-s", help="A scenario with evaders (built-in name or file)")]
    = "pursuit",
    seeds: Annotated[int, typer.Option("--seeds", min=1, max=10_000, help="Seeded starts per evader")] = 30,
    seed: Annotated[int, typer.Option("--seed", help="First seed")] = 1,
    seconds: Annotated[float, typer.Option("--seconds", min=1.0, max=3600.0,
                                           help="A chase not caught by then counts as uncaught (simulated s)")] = 120.0,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/capture.json)")] = None,
) -> None:
    """How long a ring of pursuers takes to catch each evader, in-process with the world's physics and the
    agent's own steering (simulated time, deterministic per seed), beside each chase's travel floor."""
    from hwrom.bench.capture import run_capture_bench

    from .scenario import ScenarioError, load

    try:
        sc = load(scenario)
    except ScenarioError as exc:
        raise typer.BadParameter(str(exc), param_hint="--scenario") from None
    if not sc.world.evaders:
        raise typer.BadParameter(f"{scenario!r} has no evaders", param_hint="--scenario")
    result = run_capture_bench(sc, range(seed, seed + seeds), seconds, say=lambda line: err.print(line))
    table = Table(title=f"hwrom bench capture ({sc.name}, {seeds} starts per evader, simulated s)")
    cols = ("chases", "captured", "uncaught", "median_s", "p90_s", "max_s", "over_2x_median", "ratio_to_floor_median")
    for c in ("evader", *cols):
        table.add_column(c)
    for name, row in [*result["evaders"].items(), ("all", result["all"])]:
        table.add_row(name, *(str(row.get(c)) for c in cols))
    _wide().print(table)
    _write("capture", result, as_json, out)


@app.command()
def web(
    scenarios: Annotated[str, typer.Option("--scenarios", help="Comma-separated scenario names")] = "web-big,web-cluster",
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated seeds (default: the committed ones)")] = "",
    real: Annotated[bool, typer.Option("--processes", help="Real robot processes and a world (default: the sim)")] = False,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where each real run's directory goes")] = Path("runs"),
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/web.json)")] = None,
) -> None:
    """The unbalanced sweeps with the horizontal web off and on, same seeds, in one run: makespan and
    messages per allocated subtask, and the ratios on/off (docs/web.md)."""
    from hwrom.bench.web import run_web_bench
    from hwrom.bench.web_scenarios import SEEDS
    from hwrom.cli.scenario import ScenarioError, load

    names = tuple(s.strip() for s in scenarios.split(",") if s.strip())
    for n in names:
        try:
            load(n)
        except ScenarioError as exc:
            raise typer.BadParameter(str(exc), param_hint="--scenarios") from None
    try:
        chosen = tuple(int(x) for x in seeds.split(",") if x.strip()) or SEEDS
    except ValueError:
        raise typer.BadParameter(f"{seeds!r}: expected comma-separated integers", param_hint="--seeds") from None
    result = run_web_bench(names, chosen, real=real, runs_dir=runs_dir)
    table = Table(title=f"hwrom bench web ({result['driver']})")
    for c in ("scenario", "seed", "makespan off s", "makespan on s", "ratio", "msgs/subtask off",
              "msgs/subtask on", "web msgs", "robots lent"):
        table.add_column(c)
    for name, row in result["scenarios"].items():
        for p in row["runs"]:
            table.add_row(name, str(p["seed"]), str(p["off"]["makespan_s"]), str(p["on"]["makespan_s"]),
                          str(p["makespan_ratio"]), str(p["off"]["messages_per_subtask"]),
                          str(p["on"]["messages_per_subtask"]), str(p["on"]["web_messages"]),
                          str(p["on"]["robots_lent"]))
        table.add_row(name, "median", str(row["makespan_off_s"]), str(row["makespan_on_s"]), str(row["makespan_ratio"]),
                      str(row["messages_per_subtask_off"]), str(row["messages_per_subtask_on"]), "",
                      str(row["robots_lent"]))
    _wide().print(table)
    _write("web", result, as_json, out)
