"""Fixtures of the view tests: a view server on a run directory, and a headless Debian chromium.

Playwright drives the system's chromium (``apt-get install chromium``, which ``make test`` does):
its own browser download is not used. Screenshots go to ``$HWROM_TEST_ARTIFACTS`` (default
``runs/test-artifacts``).
"""

from __future__ import annotations

import json
import os
import shutil
import time
import urllib.request
from pathlib import Path
from typing import Iterator

import pytest

from hwrom.view.server import Background, ViewOptions, make_app
from hwrom.view.source import RunDirSource

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("HWROM_TEST_ARTIFACTS", ROOT / "runs" / "test-artifacts"))


def wait_http(url: str, timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return json.load(r)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class Served:
    def __init__(self, run_dir: Path, opts: ViewOptions = ViewOptions(), inject=None) -> None:
        self.source = RunDirSource(run_dir)
        self.app = make_app(self.source, opts, inject)
        self.bg = Background(self.app)
        self.url = self.bg.url
        wait_http(self.url + "api/meta")

    def stop(self) -> None:
        self.bg.stop()


@pytest.fixture
def serve() -> Iterator:
    started: list[Served] = []

    def start(run_dir: Path, opts: ViewOptions = ViewOptions(), inject=None) -> Served:
        s = Served(run_dir, opts, inject)
        started.append(s)
        return s
    yield start
    for s in started:
        s.stop()


@pytest.fixture(scope="session")
def browser():
    exe = shutil.which("chromium")
    if exe is None:
        pytest.skip("no chromium on PATH (make test installs it: apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser, request):
    ctx = browser.new_context(viewport={"width": 1400, "height": 800})
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    yield pg
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(ARTIFACTS / f"{request.node.name}.png"))
    ctx.close()
    assert not errors, errors  # a script error on the page fails the test
