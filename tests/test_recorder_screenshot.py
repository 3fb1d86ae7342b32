"""scripts/rerun_screenshot.py on a tiny recording: rerun's viewer headless, rendering in software (lavapipe)."""

from __future__ import annotations

import glob
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from processes import run_script  # tests/processes.py

import solo_gym
from solo_gym import recorder as rec_mod

pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'solo-gym[viz]')")
Image = pytest.importorskip("PIL.Image", reason="Pillow not installed (the dev extra)")

ICD_FOLDERS = ("/usr/share/vulkan/icd.d", "/usr/local/share/vulkan/icd.d", "/etc/vulkan/icd.d")


def _missing() -> str | None:
    """Return why the headless viewer cannot render here, or None."""
    try:
        import rerun_cli
    except ImportError:
        return "the rerun viewer (rerun-cli, shipped with rerun-sdk) is not installed"
    if not (Path(rerun_cli.__file__).parent / "rerun").exists():
        return "the rerun viewer binary is missing from rerun-cli"
    listed = os.environ.get("VK_ICD_FILENAMES", "") + os.pathsep + os.environ.get("VK_DRIVER_FILES", "")
    found = "lvp_icd" in listed or any(glob.glob(os.path.join(folder, "lvp_icd*.json")) for folder in ICD_FOLDERS)
    if not found:
        return "Mesa's software Vulkan renderer lavapipe is not installed (Debian: apt-get install mesa-vulkan-drivers)"
    return None


@pytest.mark.skipif(_missing() is not None, reason=str(_missing()))
def test_screenshot_of_a_tiny_episode_is_a_picture(tmp_path):
    rrd, png = tmp_path / "tiny.rrd", tmp_path / "tiny.png"
    env = rec_mod.RerunRecorder(gym.make(solo_gym.ENV_ID, controller="linear", command="straight"), path=str(rrd))
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(env.action_space.shape))
    env.close()
    args = ("--rrd", str(rrd), "--out", str(png), "--time", "0.05", "--window", "640x360", "--width", "320")
    run_script("rerun_screenshot.py", *args, "--settle", "1", timeout=120)
    image = Image.open(png)
    assert image.size == (320, 180)  # the viewer's 640 x 360 window scaled to --width
    pixels = np.asarray(image.convert("RGB")).reshape(-1, 3).astype(float)
    assert len(np.unique(pixels, axis=0)) > 16 and pixels.std(axis=0).max() > 10  # drawn, not a blank frame
