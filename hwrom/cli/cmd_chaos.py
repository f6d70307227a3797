"""``hwrom chaos``: run a scenario under a nemesis (real processes, or ``--sim``), check the history."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from hwrom.harness.check import Limits
from hwrom.harness.nemesis import NemesisError, load as load_nemesis

from .cmd_check import print_report
from .common import HeartbeatS, KeysDir, LeaseMs, SuspectS, ZenohConfig, err, fail, given, setup_logging
from .run import RunOptions
from .scenario import ScenarioError, load


def chaos(
    scenario: Annotated[str, typer.Option("--scenario", "-s", help="Scenario TOML file or built-in name")] = "sweep",
    nemesis: Annotated[str | None, typer.Option("--nemesis", help="Nemesis TOML file or built-in name "
                                                "(default: the scenario's own, e.g. sweep), or random: "
                                                "one drawn per seed")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of the nemesis's target picks (and, with --sim, "
                                             "of the network); default: the nemesis file's")] = None,
    robots: Annotated[int | None, typer.Option("--robots", "-n", min=1, max=1000, help="Robots (overrides the file)")] = None,
    timeout_s: Annotated[float | None, typer.Option("--timeout-s", min=1.0, help="Give up after this, s "
                                                    "(overrides the scenario)")] = None,
    sim: Annotated[bool, typer.Option("--sim", help="On the simulated network (robot_agent.simnet), no processes")] = False,
    seeds: Annotated[int, typer.Option("--seeds", min=1, max=100_000, help="--sim: this many seeds, from --seed")] = 1,
    wall_s: Annotated[float, typer.Option("--wall-s", min=0.0, help="--sim: wall-clock seconds one run may take "
                                          "(the guard ends it, reported)")] = 600.0,
    shrink: Annotated[int, typer.Option("--shrink", min=0, help="--sim: shrink this many failing seeds to a "
                                        "smallest failing nemesis file")] = 1,
    shrink_runs: Annotated[int, typer.Option("--shrink-runs", min=1, help="--sim: runs one shrink may take")] = 80,
    settle_s: Annotated[float, typer.Option("--settle-s", min=0.0, help="Two live holders tolerated this long, s")]
    = Limits.settle_s,
    reaward_s: Annotated[float, typer.Option("--reaward-s", min=0.001, help="Orphans taken up again within, s")]
    = Limits.reaward_s,
    as_json: Annotated[bool, typer.Option("--json", help="Print only the report on stdout")] = False,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where run directories go")] = Path("runs"),
    lease_ms: LeaseMs = 1000,
    heartbeat_s: HeartbeatS = None,
    suspect_s: SuspectS = None,
    zenoh_config: ZenohConfig = None,
    secure: Annotated[bool, typer.Option("--secure", help="Mutual TLS, the society's access control and signed "
                                         "messages on every link (throwaway keys unless --keys)")] = False,
    keys_dir: KeysDir = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
) -> None:
    """Run a scenario while a nemesis injects faults; check the merged history; exit 1 on any violation."""
    setup_logging(verbose)
    if sim and (secure or keys_dir is not None):
        fail("--secure and --keys secure real processes: the simulated network has no links to secure (drop --sim)")
    try:
        sc = load(scenario, robots=robots, timeout_s=timeout_s,
                  failure_detection={"heartbeat_s": heartbeat_s, "suspect_s": suspect_s})
    except ScenarioError as exc:
        fail(str(exc) + given(heartbeat_s=heartbeat_s, suspect_s=suspect_s))
    drawn = nemesis == "random"
    try:
        nem = None if drawn else load_nemesis(nemesis or sc.name)
    except NemesisError as exc:
        fail(str(exc))
    seed = (1 if nem is None else nem.seed) if seed is None else seed
    limits = Limits(settle_s=settle_s, reaward_s=reaward_s)
    out_dir = runs_dir / f"nemesis-{sc.name}-{'random' if nem is None else nem.name}"
    if sim:
        from hwrom.harness.hunt import hunt

        err.print(f"[bold]hwrom chaos --sim[/] scenario [cyan]{sc.name}[/] nemesis "
                  f"[cyan]{'random' if nem is None else nem.name}[/]: {sc.robots} robots, seeds {seed}..{seed + seeds - 1}")
        summary = hunt(sc, nem, range(seed, seed + seeds), limits, wall_s=wall_s, out_dir=out_dir,
                       shrink_seeds=shrink, shrink_runs=shrink_runs, progress=lambda m: err.print(m, highlight=False))
        if as_json:
            print(json.dumps(summary, indent=2))
        if "distribution" in summary:
            print_distribution(summary)
        v = summary["violations"]
        err.print(f"{summary['runs']} runs: {summary['finished']} finished, {sum(v.values())} violations "
                  f"({', '.join(f'{k} {n}' for k, n in v.items())}); failing seeds: {summary['failing_seeds'][:20]}",
                  highlight=False)
        walled = {s: g for s, g in summary["guards"].items() if g.startswith("wall")}
        if walled:
            err.print(f"[yellow]{len(walled)} runs ended by the wall-clock guard[/]: seeds {sorted(walled)[:20]}",
                      highlight=False)
        if "security" in summary:
            sec = summary["security"]
            print_hostile({"forged": sec["forged"], "forged_total": sum(sec["forged"].values())}, sec["refused"],
                          passed=sec["passed"], legit=sec["legit_refused"], core=sec["core_refused"])
        for seed_, error in list(summary["errors"].items())[:5]:
            err.print(f"[red]seed {seed_}: the core raised[/] {error}", highlight=False)
        for seed_, sh in summary["shrunk"].items():
            err.print(f"seed {seed_} ({', '.join(sh['signature'])}) shrunk from {sh['lines_before']} fault lines "
                      f"({sh['starts_before']} starts) to {sh['lines']} in {sh['runs']} runs{' (budget used up)' if sh['exhausted'] else ''}"
                      f"{'' if sh['verified'] else ' (NOT failing on the full horizon)'}: "
                      f"{sh.get('file', '')}", highlight=False)
        if not summary["ok"]:
            raise typer.Exit(1)
        return
    from hwrom.harness.chaos import run_chaos

    if nem is None:  # the same draw as in the sim; the targets are picked live
        from hwrom.harness.generate import draw, probe, write

        nem = draw(seed, probe(sc))
        err.print(f"drawn nemesis: {write(nem, out_dir / f'seed-{seed}.toml')}", highlight=False)

    err.print(f"[bold]hwrom chaos[/] scenario [cyan]{sc.name}[/] nemesis [cyan]{nem.name}[/]: {sc.robots} robots, "
              f"{len(nem.fault)} fault lines, seed {seed}")
    opts = RunOptions(runs_dir=runs_dir, lease_ms=lease_ms, zenoh_config=zenoh_config,
                      secure=secure or keys_dir is not None, keys_dir=keys_dir)
    if opts.secure:
        from hwrom.secure.keystore import KeystoreError

        try:
            report = run_chaos(sc, nem, seed, opts, limits)
        except KeystoreError as exc:
            fail(f"--keys: {exc}")
    else:
        report = run_chaos(sc, nem, seed, opts, limits)
    err.print("faults fired (s after the tasks were submitted):")
    for f in report["nemesis"]["fired"]:
        what = f.get("skipped") or ", ".join(f["targets"]) + (f" (errors: {'; '.join(f['errors'])})"
                                                               if f.get("errors") else "")
        role = f"end of {f['end_of']}" if "end_of" in f else f["role"] + (f" {f['level']}" if f.get("level") else "")
        err.print(f"  +{f['t_s']:.1f} s {f['action']} ({role}): {what}", highlight=False)
    if as_json:
        print(json.dumps(report, indent=2))
    check = report["check"]
    print_report(check)
    if "hostile" in report:
        print_hostile(report["hostile"], report["messages"]["refused"])
    err.print(f"{report['tasks_done']}/{report['tasks_total']} tasks done in {report['duration_s']:.1f} s; "
              f"run dir {report['run_dir']}", highlight=False)
    if not report["ok"]:
        err.print(f"[red]failed:[/] {report['reason'] or 'invariant violations'}", highlight=False)
        raise typer.Exit(1)
    err.print("[green]every task done, no violation[/]")


def print_hostile(hostile: dict, refused: dict, passed: dict | None = None, legit: dict | None = None,
                  core: dict | None = None) -> None:
    """A forge's traffic and the refusals by reason (the verifiers', and apart the cores' when given), on stderr."""
    err.print(f"forged: {hostile['forged_total']} messages ("
              + ", ".join(f"{k} {n}" for k, n in hostile["forged"].items()) + ")", highlight=False)
    err.print("refused by reason: " + (", ".join(f"{k} {n}" for k, n in refused.items()) or "none"), highlight=False)
    if core:
        err.print("refused by the cores (live ones at the end): " + ", ".join(f"{k} {n}" for k, n in core.items()),
                  highlight=False)
    if passed:
        err.print(f"[red]hostile messages a verifier let through:[/] {passed}", highlight=False)
    if legit:
        err.print(f"[red]robots' own messages refused:[/] {legit}", highlight=False)
    for e in hostile.get("errors", [])[:5]:
        err.print(f"[red]forge:[/] {e}", highlight=False)


def print_distribution(summary: dict) -> None:
    """The drawn nemeses' distribution, on stderr: per seed, by kind and role, fired against drawn."""
    d = summary["distribution"]
    n = d["seeds"]
    err.print(f"drawn nemeses (span {summary['space']['span_s']} s, team levels {summary['space']['levels']}): "
              f"{d['faults_fired']} of {d['faults_drawn']} fault starts fired on a robot holding the role; "
              f"fired per seed {d['fired_per_seed']}", highlight=False)
    err.print(f"  seeds with 3..10 fired {d['seeds_with_3_to_10_fired']}/{n}, a leader hit "
              f"{d['seeds_with_a_leader_hit']}/{n}, faults overlapping {d['seeds_with_overlap']}/{n}, "
              f"a partition {d['seeds_with_a_partition']}/{n}; durations {d['duration_s']}", highlight=False)
    err.print("  " + ", ".join(f"{k} {v['fired']}/{v['drawn']}" for k, v in d["by_kind_and_role"].items()),
              highlight=False)
    if "nemesis_files" in summary:
        err.print(f"  each seed's nemesis: {summary['nemesis_files']}/seed-N.toml", highlight=False)
