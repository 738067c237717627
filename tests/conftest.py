"""Fixtures of the browser tests: Debian's Chromium driven by Playwright.

Where no Chromium is found the browser tests skip with a message, unless
``APF_VIZ_REQUIRE_BROWSER=1`` (set by ``.ci/run``), which makes that a failure.
"""

from __future__ import annotations

import os

import pytest

from apf_viz.app.browser import CHROMIUM_ARGS, chromium_path


@pytest.fixture(scope="session")
def browser():
    required = os.environ.get("APF_VIZ_REQUIRE_BROWSER") == "1"
    path = chromium_path()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if path is None or sync_playwright is None:
        what = "no Chromium found (install Debian's chromium)" if path is None else "playwright is not installed"
        if required:
            pytest.fail(f"browser tests required (APF_VIZ_REQUIRE_BROWSER=1) but {what}")
        pytest.skip(f"browser tests skipped: {what}")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        yield b
        b.close()
