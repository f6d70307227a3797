"""The CLI's tools against a secured society on real processes: ``hwrom task submit --keys``."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom.cli.run import RunOptions, run_scenario
from hwrom.cli.scenario import load
from hwrom.secure.keystore import Keystore

pytestmark = pytest.mark.processes
runner = CliRunner()


def test_submit_with_the_societys_keys_and_not_with_others(tmp_path: Path) -> None:
    sc = load("visit")
    other = Keystore.init(tmp_path / "other", sc.society)
    results: dict[str, object] = {}

    def tools(client, group, run_dir: Path, ending: bool = False) -> None:
        if ending or results:
            return
        base = ["task", "submit", "--kind", "visit", "-p", "x=3", "-p", "y=3", "--society", sc.society,
                "--connect", client.t.net.connect[0], "--timeout-s", "5"]
        results["cli"] = runner.invoke(app, base + ["--id", "by-cli", "--keys", str(run_dir / "keys")])
        results["other"] = runner.invoke(app, base + ["--id", "by-other", "--keys", str(other.root)])
        results["viewer"] = runner.invoke(app, base + ["--id", "by-viewer", "--keys", str(run_dir / "keys"),
                                                       "--as", "viewer", "--timeout-s", "2"])
        results["plain"] = runner.invoke(app, base[:-4] + ["--connect", client.t.net.connect[0].replace("tls/", "tcp/"),
                                                           "--id", "by-plain", "--keys", str(run_dir / "keys")])

    report = run_scenario(sc, RunOptions(runs_dir=tmp_path / "runs", secure=True), tick=tools)
    assert report["result"] == "ok", report["reason"]
    cli, oth, viewer, plain = (results[k] for k in ("cli", "other", "viewer", "plain"))
    assert cli.exit_code == 0 and "accepted" in cli.output, cli.output
    assert oth.exit_code == 2 and "does not verify against our CA" in oth.output, oth.output
    # the viewer's submission is dropped by the router's access control: nobody ever hears it
    assert viewer.exit_code == 1 and "was not accepted" in viewer.output, viewer.output
    assert plain.exit_code == 2 and "tls/ endpoints" in plain.output, plain.output
    assert "by-cli" in {t["id"] for t in report["tasks"]} and "by-viewer" not in {t["id"] for t in report["tasks"]}
