"""The real Rerun viewer, headless on software Vulkan (lavapipe), opens the paper scenario's
recording on its stored blueprint, and the screenshot shows plotted data: every panel of
the NEDC tab holds its series' colour, the motor map its colour scale, the lane its modes.

Needs the ``rerun`` command (rerun-sdk) and lavapipe (Debian: ``mesa-vulkan-drivers``
``libvulkan1``); skipped, with the reason, when either is missing, unless
``EVSIM_REQUIRE_ALL_TESTS`` is set (CI), where it fails.
"""

from __future__ import annotations

import ctypes.util
import glob
import os
import shutil
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from evsim.output import recording as R

pytestmark = pytest.mark.viewer

#: Where the ICD loader finds lavapipe (mesa-vulkan-drivers).
_ICD_GLOBS = ("/usr/share/vulkan/icd.d/lvp_icd*.json", "/etc/vulkan/icd.d/lvp_icd*.json")


def _lavapipe_missing() -> str | None:
    if ctypes.util.find_library("vulkan") is None:
        return "the Vulkan loader (Debian package libvulkan1) is not installed"
    if not any(glob.glob(g) for g in _ICD_GLOBS):
        return "lavapipe, Mesa's software Vulkan (Debian package mesa-vulkan-drivers), is not installed"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _near(img: np.ndarray, rgb: tuple[Any, ...], tol: int = 30) -> np.ndarray:
    """Pixels within ``tol`` of a colour in every channel."""
    return np.all(np.abs(img.astype(np.int16) - np.rint(rgb).astype(np.int16)) <= tol, axis=-1)


def _screenshot(rrd: Path, png: Path, rerun_exe: str) -> None:
    from rerun.experimental import ViewerClient

    with ViewerClient.spawn(
        headless=True, port=_free_port(), hide_welcome_screen=True, executable_path=rerun_exe
    ) as viewer:
        try:
            viewer.open(str(rrd.resolve()))  # waits for the initial load
            viewer.set_time(R.TIME_TIMELINE, duration=300.0, play_state="paused")
            time.sleep(2.0)  # let the views query and paint once
            viewer.save_screenshot(str(png.resolve()))
        finally:
            viewer.quit()


def _panels(img: np.ndarray) -> dict[str, np.ndarray]:
    """Regions of the NEDC overview (fractions of the window, from the stored blueprint:
    figures on the left 3/5, five plots of equal height; map, lanes and events right)."""
    h, w = img.shape[:2]

    def box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
        return img[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w)]

    top, bottom = 0.09, 0.97
    band = (bottom - top) / 5
    plots = ["speed", "force", "power", "battery", "soc"]
    out = {p: box(0.02, top + i * band, 0.58, top + (i + 1) * band) for i, p in enumerate(plots)}
    out["map"] = box(0.61, 0.10, 0.99, 0.45)
    out["lanes"] = box(0.61, 0.50, 0.99, 0.72)
    return out


def test_viewer_shows_the_paper_figures_map_and_lanes(
    paper_recording: Any,
    rerun_exe: str,
    require_tool: Callable[[str], None],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    reason = _lavapipe_missing()
    if reason:
        require_tool(reason)
    from PIL import Image  # a dependency of rerun-sdk

    xdg = tmp_path / "xdg"
    xdg.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(xdg))
    monkeypatch.setenv("RUST_LOG", "error")
    png = tmp_path / "viewer.png"
    for attempt in range(2):  # a screenshot can precede the first paint of the data
        _screenshot(paper_recording.path, png, rerun_exe)
        img = np.asarray(Image.open(png).convert("RGB"))
        panels = _panels(img)
        if _near(panels["soc"], R._COLORS["soc"]).sum() > 200 or attempt == 1:
            break
    if out_dir := os.environ.get("EVSIM_SCREENSHOT_DIR"):
        shutil.copy(png, Path(out_dir) / "viewer_nedc.png")
    print(f"\nscreenshot: {png}")

    # not an empty or loading screen: a rich picture
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 2000

    # every paper panel draws its series (pixel counts of the series' own colours)
    expect = {
        "speed": ["speed_mps"],
        "force": ["force_shaft_n"],
        "power": ["shaft_power_w", "motor_elec_power_w"],
        "battery": ["battery_power_w"],
        "soc": ["soc"],
    }
    for panel, columns in expect.items():
        for c in columns:
            n = int(_near(panels[panel], R._COLORS[c]).sum())
            assert n > 300, f"{panel} panel: {n} pixels of {c}'s colour"

    # the efficiency map: many colours of the viridis scale, yellow (high efficiency) and
    # violet (low); the operating point in red
    m = panels["map"]
    assert len(np.unique(m.reshape(-1, 3), axis=0)) > 300
    assert _near(m, (253, 231, 37), 60).sum() > 500
    assert _near(m, (68, 1, 84), 50).sum() > 50
    assert _near(m, (255, 40, 40), 40).sum() > 20

    # the mode lane: motoring, recuperation and standstill stretches (the viewer draws
    # lanes at about 0.78 of their configured brightness)
    lanes = panels["lanes"]
    for mode in ("motoring", "recuperation", "standstill"):
        rgba = R.MODE_COLORS[mode]
        rgb = np.array([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255])
        n = int((_near(lanes, tuple(rgb), 20) | _near(lanes, tuple(rgb * 0.78), 20)).sum())
        assert n > 300, f"mode lane: {n} pixels of {mode}'s colour"
