"""Headless Chromium for the viewer tests (Debian's package, driven by Playwright).

Outside CI a missing browser skips the browser tests; in CI (CI=true) it fails them, so a
broken install can never pass silently.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator

import numpy as np
import pytest

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 900, "height": 600}


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def launch() -> Iterator[object]:
    """A Playwright page factory with a fresh user-data dir; closes the browser at the end."""
    executable = chromium_path()
    if executable is None:
        message = "Debian's chromium is not installed (apt-get install -y chromium)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="pdrbf-chromium-")
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile, executable_path=executable, args=CHROMIUM_ARGS, viewport=VIEWPORT
        )
        try:
            yield context
        finally:
            context.close()
            shutil.rmtree(profile, ignore_errors=True)


def screenshot(page: object) -> np.ndarray:
    """The page as an RGB array in [0, 1], shape (H, W, 3)."""
    import io

    import matplotlib.image as mpimg

    data = page.screenshot()  # type: ignore[attr-defined]
    return np.asarray(mpimg.imread(io.BytesIO(data), format="png"))[..., :3]


def colour_pixels(
    image: np.ndarray, rgb: tuple[float, float, float], tolerance: float = 0.18
) -> int:
    """Pixels whose chromaticity matches ``rgb`` (shading changes brightness, not hue much)."""
    target = np.asarray(rgb, dtype=float)
    target = target / target.sum()
    total = image.sum(axis=2, keepdims=True)
    chroma = image / np.maximum(total, 1e-6)
    saturated = image.max(axis=2) - image.min(axis=2) > 0.15
    close = np.abs(chroma - target).max(axis=2) < tolerance * target.max()
    return int(np.count_nonzero(close & saturated))
