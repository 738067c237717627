"""The system's Chromium, for ``apf-viz bench --view`` (which drives the app in a real
browser through Playwright, an optional extra): where it is and the flags it runs with
here. The browser tests launch it the same way."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
]  # fmt: skip
"""Headless Chromium's flags here: no sandbox (containers), WebGL in software, and no
calls home on a closed network. The browser tests use the same."""


def chromium_path() -> str | None:
    """The system Chromium (``APF_VIZ_CHROMIUM`` names another binary), or None."""
    explicit = os.environ.get("APF_VIZ_CHROMIUM")
    if explicit:
        return explicit if Path(explicit).exists() else None
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


def require_chromium() -> str:
    """:func:`chromium_path`, or ``RuntimeError`` saying how to get one."""
    path = chromium_path()
    if path is None:
        raise RuntimeError("no Chromium found: the view benchmark needs a browser (apt install chromium)")
    return path
