"""`hwrom replay` on the recorded pursuit run: a PNG with every team's colour and the fault mark, a GIF."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom.view.history import load
from hwrom.view.replay import FAULT, PALETTE, frame_times

RUN = Path(__file__).parent / "fixtures" / "pursuit-kill"
runner = CliRunner()


def pixels_of(img: Image.Image, hex_colour: str, tol: int = 12) -> int:
    rgb = np.asarray(img.convert("RGB")).astype(int)
    want = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(rgb - want).max(axis=2) <= tol).sum())


def replay(*args: str) -> str:
    result = runner.invoke(app, ["replay", *args])
    assert result.exit_code == 0, result.output
    return result.output


def test_the_png_shows_each_teams_colour_and_the_killed_leaders_fault_mark(tmp_path: Path) -> None:
    out = tmp_path / "run.png"
    replay(str(RUN), "--out", str(out))
    img = Image.open(out)
    assert img.size[0] >= 1200 and img.size[1] >= 500
    for colour in PALETTE[:3]:  # the three capture teams
        assert pixels_of(img, colour) > 200, colour
    assert pixels_of(img, PALETTE[3]) < 50  # no fourth team
    assert pixels_of(img, FAULT) > 50


def test_a_run_without_faults_has_no_fault_mark(tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(RUN, run)
    (run / "harness.events.jsonl").unlink()
    replay(str(run), "--out", str(tmp_path / "clean.png"))
    assert pixels_of(Image.open(tmp_path / "clean.png"), FAULT) < 20


def test_the_gif_has_one_frame_per_step_of_film(tmp_path: Path) -> None:
    out = tmp_path / "run.gif"
    text = replay(str(RUN), "--out", str(out), "--fps", "2", "--speed", "10")
    hist = load(RUN)
    n = len(frame_times(hist, 2.0, 10.0))
    assert n == int(hist.duration / 5.0) + 1 and f"({n} frames)" in " ".join(text.split())
    img = Image.open(out)
    assert img.n_frames == n and img.size == (720, 360)
    img.seek(n - 1)
    for colour in PALETTE[:3]:
        assert pixels_of(img, colour, tol=30) > 20, colour


def test_bad_outputs_are_one_line_errors(tmp_path: Path) -> None:
    for args, words in (([str(RUN), "--out", str(tmp_path / "x.txt")], "must end in"),
                        ([str(tmp_path / "none"), "--out", str(tmp_path / "x.png")], "not a run directory")):
        result = runner.invoke(app, ["replay", *args])
        assert result.exit_code == 2 and words in result.output and "Traceback" not in result.output


@pytest.mark.skipif(shutil.which("ffmpeg") is not None, reason="ffmpeg is installed: the mp4 would be made")
def test_an_mp4_without_ffmpeg_says_so_in_one_line(tmp_path: Path) -> None:
    result = runner.invoke(app, ["replay", str(RUN), "--out", str(tmp_path / "x.mp4")])
    assert result.exit_code == 2 and "needs ffmpeg" in result.output
