"""`hwrom export` to MCAP, read back with the mcap library's own reader."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom.view.history import load
from hwrom.view.palette import PALETTE

RUN = Path(__file__).parent / "fixtures" / "pursuit-kill"


def test_a_run_reads_back_from_mcap_with_the_map_and_the_organisation(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    result = CliRunner().invoke(app, ["export", str(RUN), "--out", str(out)])
    assert result.exit_code == 0, result.output
    hist = load(RUN)
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics == {"/scene": "foxglove.SceneUpdate", "/organisation": "hwrom.OrganisationEvent"}
        msgs = [(ch.topic, m.log_time, json.loads(m.data)) for _, ch, m in reader.iter_messages()]
    scenes = [d for topic, _, d in msgs if topic == "/scene"]
    orgs = [d for topic, _, d in msgs if topic == "/organisation"]
    assert len(scenes) == len(hist.frame_times()) and len(orgs) == len(hist.timeline())
    assert [t for _, t, _ in msgs] == sorted(t for _, t, _ in msgs)
    assert any(e["id"] == "arena" for e in scenes[0]["entities"])
    # r02 leads capture-e3 (the first team: the first colour) after the kill
    elected = next(d for d in orgs if d["name"] == "team_elected")
    assert elected["tree"]["children"][0]["leader"] == "r02" and elected["tree"]["children"][0]["term"] == 2
    later = scenes[len(scenes) // 3]  # about +18 s
    r02 = next(e for e in later["entities"] if e["id"] == "r02")
    want = PALETTE[0]
    c = r02["cylinders"][0]["color"]
    assert (round(c["r"] * 255), round(c["g"] * 255), round(c["b"] * 255)) == \
        tuple(int(want[i:i + 2], 16) for i in (1, 3, 5))
    assert {m["key"]: m["value"] for m in r02["metadata"]}["team"] == "capture-e3"


def test_a_bad_output_name_is_a_one_line_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["export", str(RUN), "--out", str(tmp_path / "x.bag")])
    assert result.exit_code == 2 and "must end in .mcap" in result.output
