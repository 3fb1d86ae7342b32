"""Screenshot the README's paired push recording in the Rerun viewer, on a headless machine.

1. ``solo-gym compare --scenario push --push-forces 30 --variants linear,footsteps --policy
   agents/policies/bc_footsteps --seeds 1 --record push/30N-phase3`` into a temporary folder
   (or ``--work DIR``): three rows side by side in ``recordings/push/30N-phase3_seed0.rrd``.
2. The Rerun viewer shipped with rerun-sdk runs headless (``rerun --headless``: no window, no X
   server) and renders in software through Vulkan: Mesa's lavapipe (Debian: ``apt-get install
   mesa-vulkan-drivers``). It listens on 127.0.0.1 only; this script drives it with rerun's
   ``ViewerClient`` (open the file, put the time cursor at ``--time``, take the screenshot) and
   stops it at the end.
3. The PNG is scaled to ``--width`` pixels and quantised to a palette (small enough for the README).

``--rrd FILE`` skips step 1 and screenshots that recording instead.

Usage: python scripts/rerun_screenshot.py [--out scripts/images/rerun_push_paired.png] [--time 3.0]
       [--rrd FILE] [--window 1600x900] [--width 1280] [--settle 8]
"""

from __future__ import annotations

import argparse
import io
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASE = "push/30N-phase3"
LOCALHOST = "127.0.0.1"
LOAD_TIMEOUT = 60.0  # seconds for the viewer to listen and to load the recording
TOAST_WAIT = 8.0  # seconds for the viewer's start-up notifications to fade (default --settle)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOCALHOST, 0))
        return int(s.getsockname()[1])


def _record(work: Path) -> Path:
    """Run the comparison with --record and return the paired recording."""
    from solo_gym.cli import main as solo_gym

    out = work / "compare"
    argv = ["compare", "--scenario", "push", "--push-forces", "30", "--variants", "linear,footsteps"]
    argv += ["--policy", str(ROOT / "agents" / "policies" / "bc_footsteps"), "--seeds", "1"]
    argv += ["--out", str(out), "--record", CASE]
    code = solo_gym(argv)
    if code != 0:
        sys.exit(f"solo-gym compare exited with {code}")
    scenario, case = CASE.split("/")
    return out / "recordings" / scenario / f"{case}_seed0.rrd"


def _screenshot(rrd: Path, at: float, size: tuple[int, int], settle: float = TOAST_WAIT) -> bytes:
    """Open ``rrd`` in a headless viewer on 127.0.0.1, put the cursor at ``at`` s and return a PNG."""
    import rerun_cli
    from rerun.experimental import ViewerClient

    port = _free_port()
    exe = Path(rerun_cli.__file__).parent / "rerun"
    cmd = [str(exe), "--bind", LOCALHOST, "--port", str(port), "--headless", "--window-size", f"{size[0]}x{size[1]}"]
    env = {**os.environ, "RERUN_APP_ONLY": "true"}
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    try:
        deadline = time.monotonic() + LOAD_TIMEOUT
        while True:
            if proc.poll() is not None:
                sys.exit(f"the headless viewer exited with {proc.returncode}:\n{proc.stderr.read().decode()[-2000:]}")
            try:
                with socket.create_connection((LOCALHOST, port), timeout=0.2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    sys.exit("the headless viewer did not listen in time")
                time.sleep(0.1)
        client = ViewerClient.connect(f"rerun+http://{LOCALHOST}:{port}/proxy")
        client.open(str(rrd))
        while client.get_state().loading or not client.get_state().recordings:
            if time.monotonic() > deadline:
                sys.exit("the viewer did not load the recording in time")
            time.sleep(0.2)
        client.set_time("sim_time", duration=at, play_state="paused")
        time.sleep(settle)
        return client.take_screenshot()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "scripts" / "images" / "rerun_push_paired.png"))
    parser.add_argument("--time", type=float, default=3.0, help="seconds into the episode (push at 2.5 s)")
    parser.add_argument("--work", help="folder for the comparison (default: a temporary one)")
    parser.add_argument("--window", default="1600x900", help="viewer size in points (default 1600x900)")
    parser.add_argument("--width", type=int, default=1280, help="width of the PNG in pixels (default 1280)")
    parser.add_argument("--rrd", help="screenshot this recording instead of running the comparison")
    parser.add_argument(
        "--settle", type=float, default=TOAST_WAIT, help=f"seconds before the screenshot (default {TOAST_WAIT:g})"
    )
    args = parser.parse_args()
    size = tuple(int(v) for v in args.window.split("x"))
    if args.rrd is not None and not Path(args.rrd).is_file():
        parser.error(f"--rrd: expected an existing .rrd file, got {args.rrd!r}")

    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(args.rrd) if args.rrd else _record(Path(args.work or tmp))
        png = _screenshot(rrd, args.time, size, args.settle)

    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    height = round(image.height * args.width / image.width)
    image = image.resize((args.width, height), Image.LANCZOS).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    image.save(args.out, optimize=True)
    print(f"wrote {args.out} ({args.width}x{height}, {os.path.getsize(args.out) / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
