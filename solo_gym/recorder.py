"""Record Solo-12 runs to Rerun: robot meshes, plan, contact forces, MPC predictions, plots.

:class:`RerunRecorder` wraps any ``solo_gym/Solo12-v0`` env (with or without a controller) and
logs every ``every``-th env step on the timeline ``"sim_time"`` (seconds of simulated time,
continuous over the episodes of one recording: each episode starts one control period after the
previous one ended). Each step only copies raw state into preallocated columns (MuJoCo poses,
the stack's plan as :meth:`~controllers.stack.ControlStack.snapshot` reports it); frame
conversions run vectorised over the buffered rows, which are sent in columns (``send_columns``)
every ``flush_every`` steps, at each reset and at ``close()``; meshes and styles are sent once,
in one call (Rerun chunks built once per process). Off (not wrapped) costs nothing.

Entity paths (all 3D data in the world frame, z up, metres):

- ``world/robot/<body>``: one MuJoCo body each (``base_link``, ``FL_SHOULDER``, ...): its visual
  mesh (``Mesh3D``, static, in the body frame) and its world pose every frame (``Transform3D``
  from MuJoCo's ``xpos``/``xquat``, exact).
- ``world/trajectory/base``: the base path; ``world/trajectory/reference``: the reference path
  (the odometry pose of the stack, or the command integrated without a controller). Both are drawn
  on the floor, one segment per logged step; the default view shows them from the start of the
  recording up to the time cursor (paper Fig. 8 in the top view).
- ``world/footholds/heuristic``: the next touchdowns of the footstep heuristic (+ residual action);
  ``world/footholds/optimised``: the footsteps variant's optimised next touchdowns of the swing
  feet (those within reach, which replace the heuristic ones); ``world/footholds/mpc``: the
  distinct footholds of the applied MPC solution over its horizon (the heuristic ones for
  linear/nonlinear, the optimised ones for footsteps). Colours per foot (FL, FR, HL, HR) from
  the ``world`` annotation context.
- ``world/footholds/heuristic_base``: the next touchdown of each foot by the heuristic alone
  (eq. 11 without the residual: what a footstep policy observes before the step, the stack's
  ``footstep_features``); ``world/footholds/residual``: the residual of the step (the policy's
  offset, base frame at touchdown) as an arrow from it; ``world/footholds/touchdown``: where
  each foot last landed (its first measured contact after a swing, MuJoCo), so the three read
  as heuristic → offset → the touchdown that resulted. For a swinging foot the arrow's tip is
  the stack's target (``world/footholds/heuristic``) within a few millimetres: the stack
  recomputes it at the step's first tick, from an estimate one tick newer.
- ``world/feet/desired``: the desired feet (swing trajectories); ``world/feet/desired_trail``:
  their last 0.3 s as line segments.
- ``world/forces/mpc`` and ``world/forces/wbc``: contact forces as arrows from the feet' contact
  points, ``FORCE_SCALE`` metres per newton, MPC forces (orange) and WBC QP forces
  f_MPC + f_comp + δf (blue) side by side (shifted ∓``FORCE_SIDE_OFFSET`` along the base x axis).
- ``world/mpc/predicted_com``: the CoM trajectory the applied MPC solution predicts over its
  horizon.
- ``world/ground``: the bumps (the env's ``terrain_height``), MuJoCo's heightfields as one
  triangle mesh (every grid point, or every k-th where they have more than
  ``GROUND_GRID_POINTS`` in all), logged at the start of each episode whose ground is new (the first,
  and any reset that changed it).
- On a field of stones or gaps (the env's ``field``): ``world/field/tops``, its tops as boxes
  (tops at z = 0, the pits below), logged as the ground is. With the foothold map (``foothold_map=True``):
  ``world/field/regions``, the convex regions the stack was handed (outlines in the world, drawn
  from the base's ground pose before the step, which is the true pose the env cut them from;
  logged when they change, every MPC period); per foot ``world/field/heuristic``, the heuristic
  target (+ residual) of its next touchdown before the projection (the residual arrow's tip),
  ``world/field/projected``, its projection onto the regions (``controllers.footholds.RegionSet``
  with the stack's inset, as the planner projects), and ``world/field/projection``, an arrow from
  the one to the other; the footsteps MPC's optimised touchdowns are ``world/footholds/optimised``.
- ``plots/velocity/{vx,vy,wz}``: measured (yaw frame) vs reference; ``plots/joint_torque``: the
  12 motor torques (Nm); ``plots/base_height`` (m, with the stack's reference height); ``plots/contacts/planned`` and
  ``plots/contacts/measured`` (per foot, stacked: foot k at k + 0.8 · in_contact);
  ``plots/mpc/solve_time_ms`` (wall clock), ``plots/mpc/iterations``, ``plots/mpc/success``,
  ``plots/mpc/failures``; ``log/mpc_status``: the MPC solver's status text when it changes.

Frames. The stack plans in its odometry frame o and the horizontal frame h (module docstring of
``controllers.stack``); neither is the world. After the reset (the robot settled on the floor) o
is the base's ground pose (x, y, yaw): its world pose ``world_T_o`` is read from MuJoCo then, and
the reference path is ``world_T_o`` ∘ (odometry pose). The stack's tasks live in h, attached to the
base: quantities in h (touchdown targets, desired feet, forces) are drawn in the base's current
ground frame (MuJoCo base x, y, yaw; z = 0 at the floor), those in o first go to h through the
current odometry pose (as the stack does). The MPC frame is h at the ground at the solve: its
world pose is the base's ground pose recorded before the env step that ran the solve (the solve
runs at the first tick of a step when a step is one MPC period, the default), else the current
one moved back by the odometry displacement since the solve. So drift between the robot and
the reference shows as a gap between the two paths, not between the robot and its footholds.

Several episodes can share one recording (:func:`paired_recording`): each recorder then logs
under its own entity root (``<root>/world/...``, ``<root>/plots/...``), all on the same
timeline from t = 0, and :func:`paired_blueprint` shows a 3D view per root over shared plots.
The rows run the same case, so they share one reference: its series (vx, vy, wz and the
reference height) are logged once under ``reference/plots/...`` (by the rows in turn, each
adding the times past those already sent, so it spans the longest row), and each row's plots
hold its measured series alone.

Rerun is an optional extra: importing this module works without it; building a recorder then
raises ``ImportError`` naming ``pip install 'solo-gym[viz]'``. Viewers (``spawn=True``: native
window; ``serve=True``: web viewer) run as ``rerun`` processes bound to 127.0.0.1 only. A native
window outlives the run; the web server ends with the recorder's ``close()`` or with this
process, however it ends (:mod:`solo_gym.tether`), and so does the viewer of :func:`view`.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import re
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.parse
import warnings
import weakref
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np

from controllers.config import LEGS, N_LEGS
from controllers.geometry import rot2, yaw_from_quat_wxyz
from solo_gym import tether

try:  # Optional extra: the env works without it.
    import rerun as rr
    import rerun.blueprint as rrb
except ImportError:  # pragma: no cover - exercised by tests/test_recorder.py with rerun hidden
    rr = None
    rrb = None

logger = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'solo-gym[viz]'"
TIMELINE = "sim_time"  # seconds of simulated time

# --- Entity paths (one place) -----------------------------------------------------------------
WORLD = "world"
ROBOT = "world/robot"
TRAJECTORY = "world/trajectory"
TRAJ_BASE = "world/trajectory/base"
TRAJ_REFERENCE = "world/trajectory/reference"
FOOTHOLDS = "world/footholds"
FOOTHOLDS_HEURISTIC = "world/footholds/heuristic"
FOOTHOLDS_OPTIMISED = "world/footholds/optimised"
FOOTHOLDS_MPC = "world/footholds/mpc"
FOOTHOLDS_BASE = "world/footholds/heuristic_base"  # eq. 11 without the residual
FOOTHOLDS_RESIDUAL = "world/footholds/residual"  # the residual as an arrow from it
FOOTHOLDS_TOUCHDOWN = "world/footholds/touchdown"  # the measured touchdowns
FEET_DESIRED = "world/feet/desired"
FEET_TRAIL = "world/feet/desired_trail"
FORCES_MPC = "world/forces/mpc"
FORCES_WBC = "world/forces/wbc"
MPC_PREDICTION = "world/mpc/predicted_com"
GROUND = "world/ground"  # the bumps' heightfields as one mesh, logged at each episode whose ground is new
FIELD = "world/field"
FIELD_TOPS = "world/field/tops"  # a field's tops (stepping stones, or the ground between gaps), as the ground
FIELD_REGIONS = "world/field/regions"  # the foothold regions the stack was handed, logged when they change
FIELD_HEURISTIC = "world/field/heuristic"  # each foot's heuristic target (+ residual), before the projection
FIELD_PROJECTED = "world/field/projected"  # its projection onto the regions
FIELD_PROJECTION = "world/field/projection"  # an arrow from the one to the other
PLOT_VELOCITY = "plots/velocity"
PLOT_VX, PLOT_VY, PLOT_WZ = "plots/velocity/vx", "plots/velocity/vy", "plots/velocity/wz"
PLOT_TORQUE = "plots/joint_torque"
PLOT_HEIGHT = "plots/base_height"
PLOT_CONTACTS = "plots/contacts"
PLOT_CONTACTS_PLANNED = "plots/contacts/planned"
PLOT_CONTACTS_MEASURED = "plots/contacts/measured"
PLOT_MPC = "plots/mpc"
PLOT_MPC_SOLVE_TIME = "plots/mpc/solve_time_ms"
PLOT_MPC_ITERATIONS = "plots/mpc/iterations"
PLOT_MPC_SUCCESS = "plots/mpc/success"
PLOT_MPC_FAILURES = "plots/mpc/failures"
LOG_MPC_STATUS = "log/mpc_status"
REFERENCE_ROOT = "reference"  # a paired recording's one reference (vx, vy, wz, height), shared by its rows

# --- Drawing constants -------------------------------------------------------------------------
FORCE_SCALE = 0.01  # metres of arrow per newton (m g / 2 ≈ 12 N → 12 cm)
FORCE_SIDE_OFFSET = 0.008  # metres; MPC arrows behind, WBC arrows ahead along the base x axis
PATH_HEIGHT = 0.002  # metres above the floor for the base and reference paths
REGION_HEIGHT = 0.003  # metres above the tops for the outlines of the foothold regions
SWING_TRAIL = 0.3  # seconds of desired-feet history drawn
CONTACT_BAR = 0.8  # height of an "in contact" bar in the stacked contact plots
FOOT_COLORS = ((230, 60, 60), (60, 180, 75), (60, 110, 230), (240, 170, 30))  # FL FR HL HR
MPC_FORCE_COLOR = (245, 130, 30)
WBC_FORCE_COLOR = (30, 160, 230)
BASE_PATH_COLOR = (235, 235, 235)
REFERENCE_PATH_COLOR = (220, 40, 160)
PREDICTION_COLOR = (150, 60, 220)
RESIDUAL_COLOR = (255, 230, 40)
TOP_COLOR = (120, 110, 100)  # a field's tops
GROUND_COLOR = (125, 120, 105)  # the bumps
GROUND_GRID_POINTS = 40_000  # most vertices of the bumps drawn (every k-th grid point beyond)
REGION_COLOR = (40, 220, 200)  # the regions handed to the stack
PROJECTION_COLOR = (40, 220, 200)
ROW_COLORS = ((235, 235, 235), (60, 200, 255), (255, 160, 40), (120, 230, 110), (250, 90, 170), (180, 140, 255))
MESH_COLOR = (205, 205, 210)
FLUSH_EVERY = 100  # env steps between sends to a live viewer (2 s of simulated time at 50 Hz)
FLUSH_EVERY_FILE = 2500  # env steps between sends to a file only (50 s: fewer, larger sends cost less per step)
VIEWER_START_TIMEOUT = 30.0  # seconds to wait for a rerun process to listen
LOCALHOST = "127.0.0.1"


# Per recording stream: the last time of the shared reference sent (paired recordings' rows, one after another).
_REFERENCE_SENT: weakref.WeakKeyDictionary[Any, dict[str, float]] = weakref.WeakKeyDictionary()


def _require_rerun() -> None:
    if rr is None:
        raise ImportError(f"Rerun is not installed: the recorder needs rerun-sdk, install it with {INSTALL_HINT}")


class _GroundPose:
    """A planar pose (x, y, yaw) on the floor: maps frame coordinates to the world."""

    __slots__ = ("x", "y", "yaw")

    def __init__(self, x: float, y: float, yaw: float) -> None:
        self.x, self.y, self.yaw = float(x), float(y), float(yaw)

    @property
    def rot(self) -> np.ndarray:
        """The rotation (2, 2) of the frame in the world."""
        return rot2(self.yaw)

    def apply(self, poses: _Poses) -> np.ndarray:
        """Return the world xy (n, 2) of the origins of frame poses ``poses``."""
        return np.column_stack([poses.x, poses.y]) @ self.rot.T + np.array([self.x, self.y])


# --- viewer processes ---------------------------------------------------------------------------
def _rerun_executable() -> str:
    """Return the path of the ``rerun`` viewer binary shipped with rerun-sdk."""
    _require_rerun()
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    try:
        import rerun_cli

        bundled = Path(rerun_cli.__file__).parent / "rerun"
        if bundled.exists():
            return str(bundled)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError(f"the rerun viewer binary was not found; reinstall it with {INSTALL_HINT}")
    return found


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOCALHOST, 0))
        return int(s.getsockname()[1])


def _has_display() -> bool:
    from solo_gym.render import has_display

    return has_display()


def _wait_listening(proc: subprocess.Popen, port: int, log_path: str, timeout: float) -> None:
    """Wait until ``proc`` accepts connections on 127.0.0.1:port, or raise RuntimeError."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            with open(log_path, encoding="utf-8", errors="replace") as f:
                tail = f.read()[-2000:]
            raise RuntimeError(f"the rerun process exited with code {proc.returncode}:\n{tail}")
        try:
            with socket.create_connection((LOCALHOST, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    proc.terminate()
    raise RuntimeError(f"the rerun process did not listen on {LOCALHOST}:{port} within {timeout:.0f} s")


def _rerun_env() -> dict[str, str]:
    return {**os.environ, "RERUN_APP_ONLY": "true"}  # an app, not a user session: no analytics prompt


def _start_rerun(args: list[str], port: int, detach: bool) -> subprocess.Popen:
    """Start ``rerun *args`` (bound to 127.0.0.1) and wait until it listens on ``port``."""
    log = tempfile.NamedTemporaryFile(prefix="solo_gym_rerun_", suffix=".log", delete=False)  # noqa: SIM115
    cmd = [_rerun_executable(), "--bind", LOCALHOST, *args]
    if detach:  # A spawned window outlives the run (as rr.spawn does).
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=_rerun_env(),
            start_new_session=True,
        )
    else:  # A web server dies with this process, however it ends.
        proc = tether.popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_rerun_env())
    log.close()
    _wait_listening(proc, port, log.name, VIEWER_START_TIMEOUT)
    return proc


def _grpc_url(port: int) -> str:
    return f"rerun+http://{LOCALHOST}:{port}/proxy"


def _web_url(web_port: int, grpc_url: str | None) -> str:
    url = f"http://{LOCALHOST}:{web_port}"
    if grpc_url is not None:
        url += "?url=" + urllib.parse.quote(grpc_url, safe="")
    return url


def check_recording_path(path: str | os.PathLike) -> Path:
    """Create the folder of a recording to write at ``path`` if needed; return the path.

    Raises ValueError saying what is wrong (an empty path, a directory, a regular file in the
    way, no permission, ...) before anything is recorded. An existing file is left unchanged.
    """
    text = os.fspath(path)
    if not str(text).strip():
        raise ValueError(f"expected a path to an .rrd file to write, got {text!r}")
    file = Path(text)
    if file.is_dir():
        raise ValueError(f"expected a path to an .rrd file to write, got the directory {str(file)!r}")
    for folder in (file.parent, *file.parent.parents):
        if folder.exists():
            if not folder.is_dir():
                raise ValueError(f"cannot write a recording to {str(file)!r}: {str(folder)!r} is a file, not a folder")
            break
    existed = file.exists()
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        with open(file, "ab"):  # appends nothing: an existing file stays as it is
            pass
    except OSError as err:
        raise ValueError(f"cannot write a recording to {str(file)!r}: {err.strerror or err}") from err
    if not existed:
        file.unlink()
    return file


def check_recording(path: str | os.PathLike) -> None:
    """Raise unless ``path`` is a Rerun recording with data that Rerun's own reader can read.

    Raises FileNotFoundError when there is no file at ``path``, ValueError when it is not a
    readable recording (another kind of file, empty, corrupt or cut short) or holds no data.
    """
    _require_rerun()
    from rerun.chunk import RrdReader

    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"expected an existing .rrd file, got {str(file)!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reader warns about files without an index footer: still readable
        try:
            reader = RrdReader(file)
            # Rerun's own entities (/__properties: the recording's start time, ...) are not data.
            has_data = bool(reader.recordings()) and any(
                not chunk.entity_path.startswith("/__") for chunk in reader.stream()
            )
        except (RuntimeError, ValueError, OSError) as err:
            raise ValueError(f"{str(file)!r} is not a readable Rerun recording: {err}") from err
    if not has_data:
        raise ValueError(f"{str(file)!r} is a Rerun file without recorded data: nothing to show")


def view(path: str, *, web: bool = False) -> None:
    """Open a saved ``.rrd`` recording in the Rerun viewer; return when the viewer closes.

    ``web=True`` serves it in the web viewer on 127.0.0.1 instead (until interrupted). The
    viewer process ends with this one. Raises FileNotFoundError or ValueError (see
    :func:`check_recording`) for a file the viewer could not show, before starting it.
    """
    check_recording(path)
    file = Path(path)
    exe = _rerun_executable()
    if web:
        port, web_port = _free_port(), _free_port()
        cmd = [exe, "--bind", LOCALHOST, "--serve-web", "--port", str(port), "--web-viewer-port", str(web_port)]
        cmd += ["--", str(file)]  # a file named like an option (--bind=...) stays a file
        logger.info("serving %s at %s (Ctrl-C to stop)", file, _web_url(web_port, _grpc_url(port)))
    else:
        if not _has_display():
            raise RuntimeError(
                "no display (DISPLAY/WAYLAND_DISPLAY unset) for the native viewer; use `solo-gym view FILE --web` "
                "(view(path, web=True)) and open the printed address in a browser"
            )
        cmd = [exe, "--bind", LOCALHOST, "--", str(file)]
    proc = tether.popen(cmd, env=_rerun_env())
    try:
        code = proc.wait()
    except KeyboardInterrupt:
        tether.stop(proc)
        return
    if code != 0:
        raise RuntimeError(f"the rerun viewer exited with code {code}")


# --- blueprint -------------------------------------------------------------------------------------
def entity(root: str, path: str) -> str:
    """Return the entity path ``path`` under the entity root ``root`` ("" for none)."""
    return f"{root}/{path}" if root else path


def row_root(label: str, taken: Sequence[str] = ()) -> str:
    """Return a plain entity root (letters, digits, _ - .) for the row ``label``, unlike those ``taken``.

    Never ``REFERENCE_ROOT`` (the reference the rows of a paired recording share).
    """
    root = re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "row"
    unique, k = root, 2
    while unique in taken or unique == REFERENCE_ROOT:
        unique, k = f"{root}_{k}", k + 1
    return unique


def paired_blueprint(rows: Sequence[tuple[str, str]]) -> Any:
    """Return the layout of a paired recording: a 3D view per row over shared vx and base-height plots.

    The plots draw each row's measured series and the one reference the rows share (``REFERENCE_ROOT``).

    ``rows``: (entity root, label) of each row, in the order of the views (left to right).
    """
    _require_rerun()
    since_start = rrb.VisibleTimeRanges(
        timeline=TIMELINE, start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative()
    )
    views = []
    for root, label in rows:
        world = entity(root, WORLD)
        views.append(
            rrb.Spatial3DView(
                origin=world,
                name=label,
                overrides={entity(root, TRAJ_BASE): since_start, entity(root, TRAJ_REFERENCE): since_start},
                line_grid=rrb.LineGrid3D(visible=True, spacing=0.1),
                eye_controls=rrb.EyeControls3D(
                    position=(0.55, -0.75, 0.5),
                    look_target=(0.0, 0.0, 0.15),
                    eye_up=(0.0, 0.0, 1.0),
                    tracking_entity=entity(root, f"{ROBOT}/base_link"),
                ),
            )
        )
    plots = [
        rrb.TimeSeriesView(
            origin="/",
            name=name,
            contents=[f"+ /{entity(root, path)}" for root, _ in rows] + [f"+ /{entity(REFERENCE_ROOT, path)}"],
        )
        for path, name in ((PLOT_VX, "vx (m/s): measured vs reference"), (PLOT_HEIGHT, "base height (m) vs reference"))
    ]
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(*views), rrb.Horizontal(*plots), row_shares=[2, 1]),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def paired_recording(path: str | os.PathLike, rows: Sequence[tuple[str, str]], app_id: str = "solo_gym") -> Any:
    """Return a recording stream saving to ``path`` with the :func:`paired_blueprint` of ``rows``.

    Hand it to a :class:`RerunRecorder` per row (``recording=``, ``root=``); flush and
    disconnect it when all rows are recorded (:func:`finish_recording`).
    """
    _require_rerun()
    file = check_recording_path(path)
    recording = rr.RecordingStream(app_id)
    recording.set_log_time_enabled(False)  # simulated time only (same-seed recordings are the same)
    recording.set_log_tick_enabled(False)
    recording.set_sinks(rr.FileSink(str(file)), default_blueprint=paired_blueprint(rows))
    return recording


def finish_recording(recording: Any) -> None:
    """Write out what ``recording`` buffers and close its sinks."""
    recording.flush()
    recording.disconnect()


@functools.lru_cache(maxsize=4)
def default_blueprint(controller: bool = True, field: bool = False) -> Any:
    """Return the default layout: 3D view and top view on the left, plots on the right.

    ``field``: the run has a field of stones or gaps; the top view then shows its tops, the
    foothold regions and the targets on them (``world/field/...``) and the optimised touchdowns.
    Built once per process for each pair of arguments (every recorder sends the same layout).
    """
    _require_rerun()
    since_start = rrb.VisibleTimeRanges(
        timeline=TIMELINE, start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative()
    )
    recent = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rr.TimeRangeBoundary.cursor_relative(seconds=-SWING_TRAIL),
        end=rr.TimeRangeBoundary.cursor_relative(),
    )
    trails = {TRAJ_BASE: since_start, TRAJ_REFERENCE: since_start, FEET_TRAIL: recent}
    scene = rrb.Spatial3DView(
        origin=WORLD,
        name="Solo-12",
        overrides=trails,
        line_grid=rrb.LineGrid3D(visible=True, spacing=0.1),
        eye_controls=rrb.EyeControls3D(
            position=(0.55, -0.8, 0.4),
            look_target=(0.0, 0.0, 0.15),
            eye_up=(0.0, 0.0, 1.0),
            tracking_entity=f"{ROBOT}/base_link",
        ),
    )
    top = rrb.Spatial3DView(
        origin=WORLD,
        name="Top view: base vs reference path (paper Fig. 8)",
        contents=[
            f"+ {TRAJECTORY}/**",
            f"+ {FOOTHOLDS_HEURISTIC}",
            f"+ {FOOTHOLDS_BASE}",
            f"+ {FOOTHOLDS_RESIDUAL}",
            f"+ {FOOTHOLDS_TOUCHDOWN}",
            f"+ {ROBOT}/**",
            *([f"+ {FIELD}/**", f"+ {FOOTHOLDS_OPTIMISED}"] if field else []),
        ],
        overrides={TRAJ_BASE: since_start, TRAJ_REFERENCE: since_start},
        line_grid=rrb.LineGrid3D(visible=True, spacing=0.5),
        eye_controls=rrb.EyeControls3D(
            position=(0.0, 0.0, 3.0),
            look_target=(0.0, 0.0, 0.0),
            eye_up=(0.0, 1.0, 0.0),
            tracking_entity=f"{ROBOT}/base_link",
        ),
    )
    velocity = [
        rrb.TimeSeriesView(origin=path, name=name)
        for path, name in ((PLOT_VX, "vx (m/s)"), (PLOT_VY, "vy (m/s)"), (PLOT_WZ, "wz (rad/s)"))
    ]
    tabs = [
        rrb.TimeSeriesView(origin=PLOT_TORQUE, name="joint torques (Nm)"),
        rrb.TimeSeriesView(origin=PLOT_HEIGHT, name="base height (m)"),
    ]
    if controller:
        tabs.insert(1, rrb.TimeSeriesView(origin=PLOT_CONTACTS, name="contacts (planned vs measured)"))
        tabs.insert(2, rrb.TimeSeriesView(origin=PLOT_MPC, name="MPC solver"))
        tabs.append(rrb.TextLogView(origin=LOG_MPC_STATUS, name="MPC status"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, top, row_shares=[2, 1]),
            rrb.Vertical(*velocity, rrb.Tabs(*tabs), row_shares=[1, 1, 1, 1.6]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


# --- the recorder ------------------------------------------------------------------------------------
class RerunRecorder(gym.Wrapper):
    """Log a Solo-12 env's runs to Rerun (see the module docstring for what goes where).

    Args:
        env: a ``solo_gym/Solo12-v0`` env, possibly wrapped, with or without a controller.
        path: save the recording to this ``.rrd`` file.
        spawn: stream to a native viewer window started now (needs a display).
        serve: stream to a web viewer served on 127.0.0.1 (address in :attr:`web_url`, logged).
            The server stops at :meth:`close`, and with this process however it ends (an
            uncaught exception, SIGINT, SIGTERM, SIGKILL: see :mod:`solo_gym.tether`).
        app_id: Rerun application id (recordings of one id share the viewer's layout).
        every: log every ``every``-th env step (the last step of an episode always).
        flush_every: env steps buffered between sends (live viewers lag by at most that; default
            ``FLUSH_EVERY`` with a viewer, ``FLUSH_EVERY_FILE`` to a file or a stream only).
        recording: log into this recording stream instead (e.g. :func:`paired_recording`); its
            owner closes it, :meth:`close` only sends what is buffered.
        root: the entity root of everything logged ("" for none: ``world/...``, ``plots/...``).
        label: the row's name in front of its plot series' names (e.g. "linear vx measured").
        color: RGB of its measured series in the plots (default light grey).
        shared_reference: log the reference series once for all rows of the recording, under
            ``REFERENCE_ROOT``, instead of beside each row's measured ones (default: with
            ``recording=`` and a ``root``, the rows of a :func:`paired_recording`).

    At least one of ``path``, ``spawn``, ``serve`` and ``recording`` is required; the first three combine.
    """

    def __init__(
        self,
        env: gym.Env,
        path: str | None = None,
        spawn: bool = False,
        serve: bool = False,
        app_id: str = "solo_gym",
        every: int = 1,
        *,
        flush_every: int | None = None,
        recording: Any = None,
        root: str = "",
        label: str | None = None,
        color: tuple[int, int, int] = BASE_PATH_COLOR,
        shared_reference: bool | None = None,
    ) -> None:
        _require_rerun()
        if recording is not None and (path or spawn or serve):
            raise ValueError("RerunRecorder takes either recording= (a stream someone else owns) or path/spawn/serve")
        if not (path or spawn or serve or recording is not None):
            raise ValueError(
                "RerunRecorder needs somewhere to send data: path='run.rrd', spawn=True, serve=True or recording="
            )
        if flush_every is None:
            flush_every = FLUSH_EVERY if spawn or serve else FLUSH_EVERY_FILE
        for name, value in (("every", every), ("flush_every", flush_every)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        base = env.unwrapped
        if not hasattr(base, "physics") or not hasattr(base, "control_period"):
            raise TypeError(f"RerunRecorder wraps a solo_gym Solo12 env, got {type(base).__name__}")
        if path is not None:
            path = str(check_recording_path(path))
        if spawn and not _has_display():
            raise RuntimeError(
                "spawn=True needs a display (DISPLAY/WAYLAND_DISPLAY unset); "
                "use path='run.rrd' and view it elsewhere, or serve=True for the web viewer"
            )
        super().__init__(env)
        self.every = int(every)
        self.flush_every = int(flush_every)
        self.path = None if path is None else str(path)
        self.web_url: str | None = None
        self._server: subprocess.Popen | None = None
        self.viewer_process: subprocess.Popen | None = None  # the native viewer (spawn=True); outlives close()
        self._closed = False
        self._has_stack = getattr(base, "stack", None) is not None
        self._optimised = self._has_stack and bool(getattr(base.stack, "optimises_footsteps", False))
        field = getattr(base.physics, "foothold_map", None) is not None  # a field of stones or gaps (the blueprint's)
        # Whether the stack is handed foothold regions (the env's foothold_map option).
        self._has_map = self._has_stack and getattr(base, "foothold_source", None) is not None
        self._root = str(root).strip("/")
        self._label = label
        self._color = tuple(color)
        self._owns_recording = recording is None
        if shared_reference is None:
            shared_reference = recording is not None and bool(self._root)
        self._shared_reference = bool(shared_reference)

        self._field_view = field
        if recording is None:
            self.recording = rr.RecordingStream(app_id)
            # Simulated time only: wall-clock timelines would make same-seed recordings differ.
            self.recording.set_log_time_enabled(False)
            self.recording.set_log_tick_enabled(False)
            try:
                self._connect(path, spawn, serve)
            except BaseException:
                self._stop_server()
                raise
        else:
            self.recording = recording

        self._base_env = base  # the unwrapped env (``env.unwrapped`` walks the wrappers at every call)
        self._control_period = float(base.control_period)
        self._bind_physics(base.physics)
        self._log_static(self._physics.model)
        self._ground_drawn: Any = None  # what the ground drawn last was built from (_ground_key)

        self._global_step = 0
        self._time_offset = 0.0  # sim_time of the current episode's t = 0
        self._last_time = -math.inf
        self._world_T_o = _GroundPose(0.0, 0.0, 0.0)
        self._ref_pose = _GroundPose(0.0, 0.0, 0.0)  # reference pose without a controller
        self._last_command = np.zeros(3)
        # The base's ground pose before each of the last SOLVE_SLOTS steps, at the stack tick each began
        # (a ring: slot ``_solve_slot`` is the last step's).
        self._solve_ticks = [-1] * SOLVE_SLOTS
        self._solve_at = [_UNKNOWN_POSE] * SOLVE_SLOTS
        self._solve_slot = 0
        self._last_status: str | None = None
        self._failures_seen = 0
        self._prev_point: dict[str, np.ndarray] = {}  # last point of each path sent, joins the next segment
        self._footstep_scale = float(getattr(base, "footstep_scale", 0.0))
        self._action_size = int(np.prod(env.action_space.shape))
        self._horizon = int(base.stack.config.mpc.horizon) if self._has_stack else 0
        self._stack_seen: Any = None  # the stack whose core _row_writer is (a copy's env rebuilds it)
        self._row_writer: Any = None
        self._in_contact = np.ones(N_LEGS, dtype=bool)  # measured contacts at the last row sent
        self._touchdowns = np.full((N_LEGS, 3), np.nan)  # where each foot last landed by then, world
        self._last_regions: Any = None  # the foothold regions drawn last (the stack's object, h)
        self._clear_buffers()

    def _bind_physics(self, physics) -> None:
        """Read the robot's bodies, feet and state from ``physics`` (the env's; a new one when a reset rebuilt it)."""
        self._physics = physics
        self._bodies = self._body_list(physics.model)
        self._foot_geoms = np.asarray(physics.foot_geoms, dtype=np.int32)
        sites = np.asarray(physics.foot_sites)
        contiguous = bool((np.diff(sites) == 1).all())
        self._foot_sites = slice(int(sites[0]), int(sites[-1]) + 1) if contiguous else sites  # a view when it can be
        self._state_data: Any = None  # the MjData the views of _state_sources look into
        self._state_sources: tuple[np.ndarray, ...] = ()

    def _at(self, path: str) -> str:
        return entity(self._root, path)

    def _connect(self, path: str | None, spawn: bool, serve: bool) -> None:
        """Open the sinks: the file, a native viewer, a web viewer (viewers bound to 127.0.0.1)."""
        sinks: list[Any] = []
        if path:
            sinks.append(rr.FileSink(str(path)))
        if spawn:
            port = _free_port()
            self.viewer_process = _start_rerun(["--port", str(port), "--expect-data-soon"], port, detach=True)
            sinks.append(rr.GrpcSink(_grpc_url(port)))
        if serve:
            port, web_port = _free_port(), _free_port()
            self._server = _start_rerun(
                ["--serve-web", "--port", str(port), "--web-viewer-port", str(web_port)], port, detach=False
            )
            sinks.append(rr.GrpcSink(_grpc_url(port)))
            self.web_url = _web_url(web_port, _grpc_url(port))
            logger.info("Rerun web viewer at %s", self.web_url)
        blueprint = default_blueprint(self._has_stack, field=self._field_view)
        self.recording.set_sinks(*sinks, default_blueprint=blueprint)

    def _stop_server(self) -> None:
        if self._server is not None:
            tether.stop(self._server)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env and start a new episode on the timeline."""
        self._flush()
        obs, info = self.env.reset(seed=seed, options=options)
        if self._base_env.physics is not self._physics:  # another kind of ground: the env built its physics anew
            self._bind_physics(self._base_env.physics)
        if math.isfinite(self._last_time):
            self._time_offset = self._last_time + self._control_period
        self._log_ground()
        pose = self._base_ground_pose()
        self._world_T_o = pose
        self._ref_pose = pose
        self._last_command = np.asarray(info.get("command", np.zeros(3)), dtype=float)
        self._solve_ticks[:] = [-1] * SOLVE_SLOTS
        self._last_status = None
        self._failures_seen = 0
        self._prev_point = {}
        self._touchdowns[:] = np.nan
        self._in_contact[:] = True  # standing feet have not landed
        self._last_regions = None
        self._rows.has_pending[self._rows.reserve()] = False  # no step before a reset's row
        self._record(info)
        return obs, info

    def step(self, action):
        """Step the env and log the step (every ``every``-th one and each episode's last)."""
        if self._has_stack:
            self._before_step(action)
        else:
            self._advance_reference()
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._global_step += 1
        self._last_command = np.asarray(info.get("command", self._last_command), dtype=float)
        if self._global_step % self.every == 0 or terminated or truncated:
            self._record(info)
        if self._rows.n >= self.flush_every:
            self._flush()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Send what is buffered, finish the recording (if it is this recorder's) and stop its web server."""
        if not self._closed:
            self._closed = True
            self._flush()
            if self._owns_recording:
                self.recording.flush()
                self.recording.disconnect()
            self._stop_server()
        super().close()

    # ------------------------------------------------------------------ static content
    @staticmethod
    def _body_list(model) -> list[tuple[int, str]]:
        import mujoco

        return [
            (b, mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}") for b in range(1, model.nbody)
        ]

    def _log_static(self, model) -> None:
        """Send once: axes, foot classes, series styles and the robot's meshes in body frames."""
        styles = _static_styles(
            self._label, self._color, self._shared_reference, self._has_stack, self._optimised, self._has_map
        )
        self.recording.send_chunks(_static_chunks(self._root, styles, _mesh_entries(model, self._bodies)))

    def _log_ground(self) -> None:
        """Draw the ground at the start of the episode just reset, if it is not the one drawn last.

        The bumps (:func:`_terrain_mesh`) and a field's tops, each logged (or cleared where the
        new ground has none) at the episode's first time, so each episode shows its own ground.
        """
        physics = self._physics
        key = _ground_key(physics)
        if key == self._ground_drawn:
            return
        first = self._ground_drawn is None
        self._ground_drawn = key
        rec = self.recording
        rec.set_time(TIMELINE, duration=self._time_offset)
        try:
            mesh = _terrain_mesh(physics.model, physics.data)
            if mesh is not None:
                vertices, normals, triangles = mesh
                rec.log(
                    self._at(GROUND),
                    rr.Mesh3D(
                        vertex_positions=vertices,
                        vertex_normals=normals,
                        triangle_indices=triangles,
                        albedo_factor=GROUND_COLOR,
                    ),
                )
            elif not first:
                rec.log(self._at(GROUND), rr.Clear(recursive=False))
            field = physics.foothold_map
            if field is not None:
                rects, depth = field.layout.rects, field.layout.depth
                centers = np.column_stack([(rects[:, 0] + rects[:, 2]) / 2, (rects[:, 1] + rects[:, 3]) / 2])
                half = np.column_stack([(rects[:, 2] - rects[:, 0]) / 2, (rects[:, 3] - rects[:, 1]) / 2])
                rec.log(
                    self._at(FIELD_TOPS),
                    rr.Boxes3D(
                        centers=np.column_stack([centers, np.full(len(rects), -depth / 2)]),
                        half_sizes=np.column_stack([half, np.full(len(rects), depth / 2)]),
                        colors=[TOP_COLOR],
                        fill_mode="solid",
                    ),
                )
            elif not first:
                rec.log(self._at(FIELD_TOPS), rr.Clear(recursive=False))
        finally:
            rec.reset_time()  # the rows are sent with their own times (send_columns)

    # ------------------------------------------------------------------ per step
    def _base_ground_pose(self) -> _GroundPose:
        return _GroundPose(*self._ground_pose_now())

    def _ground_pose_now(self) -> tuple[float, float, float]:
        """Return the base's ground pose (x, y, yaw) now, from MuJoCo."""
        # Per step: the scalar yaw_from_quat_wxyz in plain floats (a numpy call on 4 numbers costs more).
        x, y, _, w, qx, qy, qz = self._physics.qpos_view[0:7].tolist()
        return x, y, math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))

    def _native_writer(self, stack) -> Any:
        """Return the stack's tick core when it writes the rows itself (the native core), else None."""
        if stack is not self._stack_seen:
            self._stack_seen = stack
            self._row_writer = stack.core if hasattr(stack.core, "write_plan_row") else None
        return self._row_writer

    def _advance_reference(self) -> None:
        """Without a controller: integrate the command of the coming step (yaw frame) in the world."""
        vx, vy, wz = (float(v) for v in self._last_command)
        dt = self._control_period
        pose = self._ref_pose
        dx, dy = pose.rot @ np.array([vx * dt, vy * dt])
        self._ref_pose = _GroundPose(pose.x + dx, pose.y + dy, pose.yaw + wz * dt)

    def _before_step(self, action) -> None:
        """Keep what the step's row needs from before the step (written ahead into the row it will fill).

        The base's ground pose: the frame h of the solve the step runs (the MPC solves at the
        first tick of a step) and of the foothold regions set then. On a step to log, the
        heuristic alone as a footstep policy sees it before the step (h of the base now) and the
        action the env turns into the residual.
        """
        stack = self._base_env.stack
        writer = self._row_writer if stack is self._stack_seen else self._native_writer(stack)
        pose = self._ground_pose_now()
        slot = self._solve_slot = (self._solve_slot + 1) % SOLVE_SLOTS
        self._solve_ticks[slot] = (stack if writer is None else writer).tick_index
        self._solve_at[slot] = pose
        rows = self._rows
        i = rows.reserve()
        rows.pre_pose[i] = pose
        logged = (self._global_step + 1) % self.every == 0  # (an episode's last step is logged without it)
        rows.has_pending[i] = logged
        if logged:
            if writer is not None:  # one native call writes the row
                writer.write_heuristic_row(self._last_command, rows.heuristic, i)
            else:
                features = stack.footstep_features(self._last_command)
                row = rows.heuristic[i]
                row[0:8] = features.heuristic_h.ravel()
                row[8:12] = features.time_to_touchdown
                row[12] = features.command[2]
            rows.action[i] = action

    def _clear_buffers(self) -> None:
        """Start an empty buffer (the arrays are kept: rows are overwritten from the first)."""
        if not hasattr(self, "_rows"):
            model = self._physics.model
            capacity = min(self.flush_every, ROWS_FIRST_CAPACITY)  # grown when needed
            self._rows = _Rows(capacity, len(self._bodies), model.nu, self._action_size, self._horizon)
        self._rows.start()
        self._status_log: list[tuple[float, str]] = []

    def _bind_state(self) -> None:
        """Point the state copy at MuJoCo's arrays: views into its data, in the order of the state block."""
        data = self._physics.data
        self._state_data = data
        sources = [data.xpos[1:].reshape(-1), data.xquat[1:].reshape(-1), data.qpos[0:7], data.actuator_force]
        if isinstance(self._foot_sites, slice):
            sources.append(data.site_xpos[self._foot_sites].reshape(-1))
        self._state_sources = tuple(sources)

    def _record(self, info: dict[str, Any]) -> None:
        """Copy the raw state of this step into the next buffer row (the env has just been reset or stepped).

        Only copies here; frame conversions and what follows from the rows (touchdowns,
        failures, measured contacts) run vectorised over all rows at the next flush.
        """
        data = self._physics.data
        if data is not self._state_data:
            self._bind_state()
        t = self._time_offset + float(info.get("time", 0.0))
        self._last_time = t
        rows = self._rows
        i = rows.next_row()
        rows.time[i] = t
        velocity, command = info.get("base_velocity", _ZERO3), info.get("command", _ZERO3)
        if isinstance(self._foot_sites, slice):
            np.concatenate((*self._state_sources, velocity, command), out=rows.state[i])
        else:  # the feet as a copy of the sites they are
            feet = data.site_xpos[self._foot_sites].reshape(-1)
            np.concatenate((*self._state_sources, feet, velocity, command), out=rows.state[i])
        if not self._has_stack:
            pose = self._ref_pose
            rows.ref_pose[i] = (pose.x, pose.y, pose.yaw)
            return
        stack = self._base_env.stack
        self._record_plan(i, t, stack)
        if self._has_map:
            rows.regions.append(stack.foothold_regions)
        ncon = data.ncon
        if ncon:
            if ncon <= CONTACT_SLOTS:
                rows.contacts[i, :ncon] = data.contact.geom  # (ncon, 2)
            else:  # more contacts than slots: the feet among them
                touching = self._foot_geoms[np.isin(self._foot_geoms, data.contact.geom[:ncon])]
                rows.contacts[i, : len(touching), 0] = touching

    def _record_plan(self, i: int, t: float, stack) -> None:
        """Copy the stack's plan after the step (as ``ControlStack.snapshot`` reports it) into row ``i``."""
        rows = self._rows
        row = rows.plan[i]
        writer = self._row_writer if stack is self._stack_seen else self._native_writer(stack)
        if writer is not None:  # one native call writes the row (PLAN_COLUMNS)
            status = writer.write_plan_row(rows.plan, i, self._horizon)
        else:
            status = _plan_row(stack.core, row, self._horizon)
        if status != self._last_status:
            self._last_status = status
            self._status_log.append((t, f"MPC status: {status}"))
        solve_tick = int(row[_SOLVE_TICK])
        if solve_tick >= 0:
            ticks, slot = self._solve_ticks, self._solve_slot
            if ticks[slot] != solve_tick:  # (the solve ran at the first tick of this step, the default, or earlier)
                slot = ticks.index(solve_tick) if solve_tick in ticks else -1
            rows.solve_pose[i] = _UNKNOWN_POSE if slot < 0 else self._solve_at[slot]

    def _touchdown_rows(self, measured: np.ndarray, feet: np.ndarray) -> np.ndarray:
        """Return where each foot last landed at each row (n, 4, 3), NaN before a first landing.

        A touchdown: a foot's first measured contact after a swing (not in contact at the row
        before, or at the last row sent), the ground point under its sphere.
        """
        n = len(measured)
        before = np.vstack([self._in_contact, measured[:-1]])
        landed = measured & ~before
        last = np.maximum.accumulate(np.where(landed, np.arange(n)[:, None], -1), axis=0)  # (n, 4) row of the landing
        points = feet[np.maximum(last, 0), np.arange(N_LEGS)]  # (n, 4, 3)
        points[..., 2] -= _foot_radius()
        touchdowns = np.where((last >= 0)[..., None], points, self._touchdowns)
        self._in_contact = measured[-1].copy()
        self._touchdowns = touchdowns[-1].copy()
        return touchdowns

    # ------------------------------------------------------------------ sending
    def _path_segments(self, xy: np.ndarray, key: str) -> np.ndarray:
        """Return one floor segment per row (n, 2, 3) joining consecutive points of a path (n, 2)."""
        pts = np.empty((xy.shape[0], 3))
        pts[:, :2] = xy
        pts[:, 2] = PATH_HEIGHT
        prev = self._prev_point.get(key)
        segments = np.empty((xy.shape[0], 2, 3))
        segments[:, 1] = pts
        segments[1:, 0] = pts[:-1]
        segments[0, 0] = pts[0] if prev is None else prev
        self._prev_point[key] = pts[-1]
        return segments

    def _flush(self) -> None:
        """Convert the buffered rows to the world and send them as columns, one call per entity."""
        rows = self._rows
        n = rows.n
        if n == 0:
            return
        rec = self.recording
        index = [rr.TimeColumn(TIMELINE, duration=rows.time[:n].copy())]

        def send(path: str, columns) -> None:
            rec.send_columns(self._at(path), indexes=index, columns=columns)

        # Per body (bodies, n, 3 or 4), in the float32 that Rerun stores: one conversion for all bodies.
        xpos = np.ascontiguousarray(rows.xpos[:n].transpose(1, 0, 2), dtype=np.float32)
        xquat = np.ascontiguousarray(rows.xquat[:n][:, :, [1, 2, 3, 0]].transpose(1, 0, 2), dtype=np.float32)  # xyzw
        unit = np.arange(n + 1, dtype=np.int32)  # one pose per row
        (translation, translation_type), (quaternion, quaternion_type) = _transform_columns()
        for k, (_, name) in enumerate(self._bodies):
            columns = [
                rr.ComponentColumn(translation, _ArrowBatch(xpos[k], translation_type), offsets=unit),
                rr.ComponentColumn(quaternion, _ArrowBatch(xquat[k], quaternion_type), offsets=unit),
            ]
            send(f"{ROBOT}/{name}", columns)
        base = rows.base[:n]  # (n, 7) position, quaternion wxyz
        base_pose = _Poses(base[:, 0], base[:, 1], yaw_from_quat_wxyz(base[:, 3:7]))  # h on the floor, per row
        velocity, command = rows.velocity[:n], rows.command[:n]
        height_ref = np.full(n, float(self._base_env.stack.base_height_ref)) if self._has_stack else None
        if self._shared_reference:
            for k, path in enumerate((PLOT_VX, PLOT_VY, PLOT_WZ)):
                send(path, _scalars(velocity[:, k]))
            send(PLOT_HEIGHT, _scalars(base[:, 2]))
            self._send_shared_reference(rows.time[:n], command, height_ref)
        else:
            measured = np.stack([velocity, command], axis=2)  # (n, 3, 2)
            for k, path in enumerate((PLOT_VX, PLOT_VY, PLOT_WZ)):
                send(path, _scalars(measured[:, k]))
            height = base[:, 2] if height_ref is None else np.column_stack([base[:, 2], height_ref])
            send(PLOT_HEIGHT, _scalars(height))
        send(PLOT_TORQUE, _scalars(rows.torque[:n]))
        ones = np.ones(n, dtype=int)  # one path segment per row
        send(TRAJ_BASE, _columns(rr.LineStrips3D, ones, strips=_strips(self._path_segments(base[:, :2], "base"))))

        if not self._has_stack:
            ref = rows.ref_pose[:n]
            send(
                TRAJ_REFERENCE, _columns(rr.LineStrips3D, ones, strips=_strips(self._path_segments(ref[:, :2], "ref")))
            )
        else:
            self._flush_plan(send, n, base_pose, ones)
        self._clear_buffers()

    def _send_shared_reference(self, times: np.ndarray, command: np.ndarray, height_ref: np.ndarray | None) -> None:
        """Send the reference rows later than those the recording's rows have sent (one series for all)."""
        sent = _REFERENCE_SENT.setdefault(self.recording, {})
        new = times > sent.get("until", -math.inf)
        if not new.any():
            return
        sent["until"] = float(times[new][-1])
        index = [rr.TimeColumn(TIMELINE, duration=times[new])]
        paths = [PLOT_VX, PLOT_VY, PLOT_WZ]
        for k, path in enumerate(paths):
            self.recording.send_columns(entity(REFERENCE_ROOT, path), indexes=index, columns=_scalars(command[new, k]))
        if height_ref is not None:
            self.recording.send_columns(
                entity(REFERENCE_ROOT, PLOT_HEIGHT), indexes=index, columns=_scalars(height_ref[new])
            )

    def _flush_plan(self, send, n: int, h: _Poses, ones: np.ndarray) -> None:
        """Send the stack's plan of the buffered rows (frames: module docstring)."""
        rows = self._rows
        plan = rows.columns(n, "plan")
        odom = _Poses(plan.odom[:, 0], plan.odom[:, 1], plan.odom[:, 2])
        send(
            TRAJ_REFERENCE,
            _columns(rr.LineStrips3D, ones, strips=_strips(self._path_segments(self._world_T_o.apply(odom), "ref"))),
        )
        world_from_o = h.compose(odom.inverse())  # o → h through the odometry pose, then h → world
        per_foot = np.tile(np.arange(N_LEGS), n)
        fours = [N_LEGS] * n

        heuristic = world_from_o.transform(plan.heuristic_o)
        send(
            FOOTHOLDS_HEURISTIC,
            _columns(rr.Points3D, fours, positions=heuristic.reshape(-1, 3), class_ids=per_foot),
        )
        if self._optimised:
            optimised = world_from_o.transform(plan.optimised_o)
            valid = plan.optimised_valid
            send(
                FOOTHOLDS_OPTIMISED,
                _columns(rr.Points3D, valid.sum(axis=1), positions=optimised[valid], class_ids=per_foot[valid.ravel()]),
            )
        feet_o = plan.feet_o  # (n, 4, 3)
        feet = world_from_o.transform(feet_o[:, :, :2], feet_o[:, :, 2])
        send(FEET_DESIRED, _columns(rr.Points3D, fours, positions=feet.reshape(-1, 3), class_ids=per_foot))
        prev = self._prev_point.get("feet")
        trail = np.empty((n, N_LEGS, 2, 3))
        trail[:, :, 1] = feet
        trail[1:, :, 0] = feet[:-1]
        trail[0, :, 0] = feet[0] if prev is None else prev
        self._prev_point["feet"] = feet[-1]
        send(
            FEET_TRAIL,
            _columns(rr.LineStrips3D, fours, strips=_strips(trail.reshape(-1, 2, 3)), class_ids=per_foot),
        )

        # Forces at the feet' contact points, the two sets side by side along the base x axis.
        contact_pts = rows.feet[:n].copy()
        contact_pts[:, :, 2] -= _foot_radius()
        side = np.zeros((n, 1, 3))
        side[:, 0, 0], side[:, 0, 1] = np.cos(h.yaw), np.sin(h.yaw)
        side *= FORCE_SIDE_OFFSET
        for path, forces, sign in ((FORCES_MPC, plan.forces_mpc, -1.0), (FORCES_WBC, plan.forces_wbc, 1.0)):
            vectors = h.rotate(forces.reshape(n, N_LEGS, 3)) * FORCE_SCALE
            send(
                path,
                _columns(
                    rr.Arrows3D,
                    fours,
                    origins=(contact_pts + sign * side).reshape(-1, 3),
                    vectors=vectors.reshape(-1, 3),
                ),
            )

        # The applied MPC solution, from its frame (h on the floor at the solve) to the world.
        has = plan.solve_tick >= 0
        if has.any():
            solve = _Poses(*plan.solve_odom[has].T)
            frame = world_from_o.select(has).compose(solve)  # the current base moved back by the odometry
            exact = rows.solve_pose[:n][has]  # the base's ground pose before the step that ran the solve
            known = ~np.isnan(exact[:, 0])
            frame.x[known], frame.y[known], frame.yaw[known] = exact[known].T
            solved = _as_slice(has)  # the horizons of the solved rows as views when they follow each other
            com = plan.predicted[solved]  # (k, N, 3)
            prediction = frame.transform(com[:, :, :2], com[:, :, 2])
            send(MPC_PREDICTION, _columns(rr.LineStrips3D, has.astype(int), strips=_strips(prediction)))
            footholds = plan.solution_footholds[solved]  # (k, N, 4, 3)
            differs = footholds[:, 1:] != footholds[:, :-1]
            changed = np.ones(footholds.shape[:3], dtype=bool)
            changed[:, 1:] = differs[..., 0] | differs[..., 1] | differs[..., 2]  # (an any() over 3 values is slow)
            row, _, foot = np.nonzero(changed)
            points = footholds[changed][:, None]  # (m, 1, 3): the distinct ones alone go to the world
            world = frame.select(row).transform(points[..., :2], points[..., 2]).reshape(-1, 3)
            lengths = np.zeros(n, dtype=int)
            lengths[np.flatnonzero(has)] = np.bincount(row, minlength=len(com))
            send(FOOTHOLDS_MPC, _columns(rr.Points3D, lengths, positions=world, class_ids=foot))
        else:  # an empty row per step (as with rows to draw): the same rows whatever the batch
            send(MPC_PREDICTION, _columns(rr.LineStrips3D, np.zeros(n, dtype=int), strips=_strips(np.empty((0, 2, 3)))))
            send(FOOTHOLDS_MPC, _no_points(n))

        measured = rows.measured(n, self._foot_geoms)
        self._flush_residual(send, n, measured)

        legs = np.arange(N_LEGS, 0, -1) - 1.0  # FL on top
        send(PLOT_CONTACTS_PLANNED, _scalars(legs + CONTACT_BAR * plan.contacts))
        send(PLOT_CONTACTS_MEASURED, _scalars(legs + CONTACT_BAR * measured))
        send(PLOT_MPC_SOLVE_TIME, _scalars(plan.mpc_solve_time * 1e3))
        send(PLOT_MPC_ITERATIONS, _scalars(plan.mpc_iterations))
        failures = plan.mpc_failures  # (n,) in the episode so far
        failed = failures > np.concatenate([[self._failures_seen], failures[:-1]])  # since the row before
        self._failures_seen = float(failures[-1])
        send(PLOT_MPC_FAILURES, _scalars(failures))
        send(PLOT_MPC_SUCCESS, _scalars(1.0 - failed))
        if self._status_log:
            times, texts = zip(*self._status_log, strict=True)
            self.recording.send_columns(
                self._at(LOG_MPC_STATUS),
                indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(times))],
                columns=rr.TextLog.columns(text=list(texts), level=["INFO"] * len(texts)),
            )

    def _flush_residual(self, send, n: int, measured: np.ndarray) -> None:
        """Send the heuristic alone, the residual as arrows from it, the measured touchdowns; on a map the field's."""
        rows = self._rows
        heuristic_columns = rows.columns(n, "heuristic")
        has = rows.has_pending[:n]
        lengths = np.where(has, N_LEGS, 0).tolist()
        pose = _Poses(*rows.pre_pose[:n][has].T)  # base ground pose before the step
        k = len(pose.x)
        heuristic_h = heuristic_columns.heuristic_base[has]  # (k, 4, 2) h before the step
        action = rows.action[:n][has].reshape(k, N_LEGS, 2)
        residual = np.clip(action, -1.0, 1.0) * self._footstep_scale  # clipped like the env's action
        turn = (
            heuristic_columns.turn_rate[has, None] * heuristic_columns.time_to_touchdown[has]
        )  # (k, 4) base yaw at touchdown
        c, s = np.cos(turn), np.sin(turn)
        residual_h = np.stack(
            [c * residual[..., 0] - s * residual[..., 1], s * residual[..., 0] + c * residual[..., 1]], -1
        )
        heuristic = pose.transform(heuristic_h)  # (k, 4, 3) on the floor
        vectors = np.zeros((k, N_LEGS, 3))
        vectors[..., :2] = pose.rotate(residual_h)
        feet = np.tile(np.arange(N_LEGS), k)
        send(FOOTHOLDS_BASE, _columns(rr.Points3D, lengths, positions=heuristic.reshape(-1, 3), class_ids=feet))
        send(
            FOOTHOLDS_RESIDUAL,
            _columns(rr.Arrows3D, lengths, origins=heuristic.reshape(-1, 3), vectors=vectors.reshape(-1, 3)),
        )
        touchdowns = self._touchdown_rows(measured, rows.feet[:n])  # (n, 4, 3), NaN before a foot's first landing
        landed = ~np.isnan(touchdowns[..., 0])
        foot = np.nonzero(landed)[1]
        send(
            FOOTHOLDS_TOUCHDOWN,
            _columns(rr.Points3D, landed.sum(axis=1), positions=touchdowns[landed], class_ids=foot),
        )
        if self._has_map:
            self._flush_field(send, n, has, pose, heuristic_h + residual_h)

    def _flush_field(self, send, n: int, has: np.ndarray, pose: _Poses, targets_h: np.ndarray) -> None:
        """Send the foothold regions where they changed, and each foot's target before and after the projection.

        ``has``: the rows with the heuristic read before their step; ``pose``: the base's ground
        pose (h) before those steps; ``targets_h`` (k, 4, 2): their heuristic targets + residual, in h.
        The regions were set in h of the true base pose at the step's start (a step is one MPC period).
        """
        from controllers.footholds import RegionSet

        rows = self._rows
        regions = rows.regions[:n]
        changed, strips, counts = [], [], []
        for k, held in enumerate(regions):
            if held is self._last_regions:
                continue
            self._last_regions = held
            changed.append(k)
            counts.append(0 if held is None else len(held))
            if held is not None:
                x, y, yaw = rows.pre_pose[k]
                rot = rot2(yaw)
                for polygon in held:
                    outline = np.empty((len(polygon) + 1, 3))
                    outline[:-1, :2] = polygon @ rot.T + (x, y)
                    outline[-1] = outline[0]
                    outline[:, 2] = REGION_HEIGHT
                    strips.append(outline)
        if changed:
            self.recording.send_columns(
                self._at(FIELD_REGIONS),
                indexes=[rr.TimeColumn(TIMELINE, duration=rows.time[changed])],
                columns=rr.LineStrips3D.columns(strips=strips).partition(counts),
            )
        inset = float(self._base_env.stack.config.planner.foothold.inset)
        projected_h = targets_h.copy()
        mapped = np.zeros(len(targets_h), dtype=bool)
        prepared: tuple[Any, Any] = (None, None)  # the last regions and their RegionSet
        for j, k in enumerate(np.flatnonzero(has)):
            held = regions[k]
            if held is None:
                continue
            if prepared[0] is not held:
                prepared = (held, RegionSet(held, inset))
            projected_h[j] = prepared[1].project(targets_h[j])[0]
            mapped[j] = True
        lengths = np.zeros(n, dtype=int)
        lengths[np.flatnonzero(has)[mapped]] = N_LEGS
        picked = pose.select(mapped)
        before = picked.transform(targets_h[mapped]).reshape(-1, 3)
        after = picked.transform(projected_h[mapped]).reshape(-1, 3)
        feet = np.tile(np.arange(N_LEGS), int(mapped.sum()))
        counts = lengths.tolist()
        send(FIELD_HEURISTIC, _columns(rr.Points3D, counts, positions=before, class_ids=feet))
        send(FIELD_PROJECTED, _columns(rr.Points3D, counts, positions=after, class_ids=feet))
        send(FIELD_PROJECTION, _columns(rr.Arrows3D, counts, origins=before, vectors=after - before))


def _ground_key(physics) -> tuple:
    """What a physics' drawn ground is built from: its config's ground (or, without a config, the physics itself)."""
    config = physics.config
    if config is None:  # a model handed in: its ground never changes in place
        return (id(physics), physics.field)
    return (config.terrain_height, config.terrain_seed, config.terrain_friction_spread, config.field)


def _grid_indices(n: int, stride: int) -> np.ndarray:
    """Every ``stride``-th of ``n`` grid points, the last one always included."""
    picked = np.arange(0, n, stride)
    return picked if picked[-1] == n - 1 else np.append(picked, n - 1)


def _terrain_mesh(model, data) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Return the world's heightfields as one triangle mesh (world frame): vertices, normals (V, 3), triangles (T, 3).

    MuJoCo's grid of each heightfield geom (x along its columns, y along its rows, z = data ·
    elevation in the geom frame), every k-th point where they have more than ``GROUND_GRID_POINTS`` in all;
    two triangles per grid cell, counter-clockwise seen from above; the normals from the grid's
    slopes (for shading). None: no heightfield.
    """
    import mujoco

    hfields = np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD) & (model.geom_bodyid == 0))
    if len(hfields) == 0:
        return None
    points = sum(int(model.hfield_nrow[h]) * int(model.hfield_ncol[h]) for h in model.geom_dataid[hfields])
    stride = max(1, math.ceil(math.sqrt(points / GROUND_GRID_POINTS)))
    vertices, normals, triangles, count = [], [], [], 0
    for g in hfields:
        h = int(model.geom_dataid[g])
        nrow, ncol = int(model.hfield_nrow[h]), int(model.hfield_ncol[h])
        half_x, half_y, elevation, _ = model.hfield_size[h]
        adr = int(model.hfield_adr[h])
        rows, cols = _grid_indices(nrow, stride), _grid_indices(ncol, stride)
        heights = model.hfield_data[adr : adr + nrow * ncol].reshape(nrow, ncol)[np.ix_(rows, cols)]
        x = np.linspace(-half_x, half_x, ncol)[cols]
        y = np.linspace(-half_y, half_y, nrow)[rows]
        z = heights * elevation
        local = np.stack(np.broadcast_arrays(x[None, :], y[:, None], z), axis=-1).reshape(-1, 3)
        rotation = data.geom_xmat[g].reshape(3, 3)
        vertices.append(data.geom_xpos[g] + local @ rotation.T)
        slope_y, slope_x = np.gradient(z, y, x) if len(rows) > 1 and len(cols) > 1 else (0.0 * z, 0.0 * z)
        up = np.stack(np.broadcast_arrays(-slope_x, -slope_y, 1.0), axis=-1).reshape(-1, 3)
        normals.append((up / np.linalg.norm(up, axis=1, keepdims=True)) @ rotation.T)
        r, c = len(rows), len(cols)
        cell = (np.arange(r - 1)[:, None] * c + np.arange(c - 1)[None, :]).ravel()  # each cell's corner (i, j)
        quads = np.stack([cell, cell + 1, cell + c + 1, cell + c], axis=1) + count
        triangles.append(np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
        count += r * c
    return tuple(
        np.concatenate(parts).astype(dtype)
        for parts, dtype in ((vertices, np.float32), (normals, np.float32), (triangles, np.uint32))
    )


@functools.lru_cache(maxsize=16)
def _static_styles(
    label: str | None, color: tuple[int, int, int], shared: bool, has_stack: bool, optimised: bool, has_map: bool
) -> tuple[tuple[bool, str, Any], ...]:
    """Return the static entries of a recorder (axes, foot classes, series and drawing styles), built once.

    Each entry: (under the shared reference's root, entity path, archetype); the archetypes are
    built (converted to Arrow) once per process and sent by every recorder alike (:func:`_static_chunks`).
    """
    entries: list[tuple[bool, str, Any]] = []

    def log(path: str, archetype: Any) -> None:
        entries.append((False, path, archetype))

    def log_reference(path: str, archetype: Any) -> None:
        entries.append((True, path, archetype))

    named = "" if label is None else f"{label} "
    log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    log(
        WORLD,
        rr.AnnotationContext([rr.AnnotationInfo(id=k, label=leg, color=FOOT_COLORS[k]) for k, leg in enumerate(LEGS)]),
    )
    for path, name in ((PLOT_VX, "vx"), (PLOT_VY, "vy"), (PLOT_WZ, "wz")):
        if shared:
            log(path, rr.SeriesLines(names=[f"{named}{name} measured"], colors=[color]))
            log_reference(
                path,
                rr.SeriesLines(names=[f"{name} reference"], colors=[REFERENCE_PATH_COLOR]),
            )
            continue
        log(
            path,
            rr.SeriesLines(
                names=[f"{named}{name} measured", f"{named}{name} reference"],
                colors=[color, REFERENCE_PATH_COLOR],
            ),
        )
    from controllers.robot import JOINT_NAMES

    log(PLOT_TORQUE, rr.SeriesLines(names=list(JOINT_NAMES)))
    heights = [f"{named}base height"] + ([f"{named}reference height"] if has_stack and not shared else [])
    if shared and has_stack:
        log_reference(
            PLOT_HEIGHT,
            rr.SeriesLines(names=["reference height"], colors=[REFERENCE_PATH_COLOR]),
        )
    log(
        PLOT_HEIGHT,
        rr.SeriesLines(names=heights, colors=[color, REFERENCE_PATH_COLOR][: len(heights)]),
    )
    log(TRAJ_BASE, rr.LineStrips3D.from_fields(colors=[BASE_PATH_COLOR], radii=[0.006]))
    log(TRAJ_REFERENCE, rr.LineStrips3D.from_fields(colors=[REFERENCE_PATH_COLOR], radii=[0.004]))
    if has_stack:
        for path, kind, width in (
            (PLOT_CONTACTS_PLANNED, "planned", 4.0),
            (PLOT_CONTACTS_MEASURED, "measured", 1.5),
        ):
            log(
                path,
                rr.SeriesLines(
                    names=[f"{leg} {kind}" for leg in LEGS], colors=list(FOOT_COLORS), widths=[width] * N_LEGS
                ),
            )
        for path, name in (
            (PLOT_MPC_SOLVE_TIME, "solve time (ms, wall clock)"),
            (PLOT_MPC_ITERATIONS, "iterations"),
            (PLOT_MPC_SUCCESS, "success (1) / failure (0)"),
            (PLOT_MPC_FAILURES, "failures (episode)"),
        ):
            log(path, rr.SeriesLines(names=[name]))
        log(FOOTHOLDS_HEURISTIC, rr.Points3D.from_fields(radii=[0.012], show_labels=False))
        if optimised:
            log(FOOTHOLDS_OPTIMISED, rr.Points3D.from_fields(radii=[0.017], show_labels=False))
        log(FOOTHOLDS_MPC, rr.Points3D.from_fields(radii=[0.006], show_labels=False))
        log(FEET_DESIRED, rr.Points3D.from_fields(radii=[0.008], show_labels=False))
        log(FEET_TRAIL, rr.LineStrips3D.from_fields(radii=[0.003], show_labels=False))
        log(FORCES_MPC, rr.Arrows3D.from_fields(colors=[MPC_FORCE_COLOR], radii=[0.004]))
        log(FORCES_WBC, rr.Arrows3D.from_fields(colors=[WBC_FORCE_COLOR], radii=[0.004]))
        log(MPC_PREDICTION, rr.LineStrips3D.from_fields(colors=[PREDICTION_COLOR], radii=[0.004]))
        log(FOOTHOLDS_BASE, rr.Points3D.from_fields(radii=[0.010], show_labels=False))
        log(
            FOOTHOLDS_RESIDUAL,
            rr.Arrows3D.from_fields(colors=[RESIDUAL_COLOR], radii=[0.003], show_labels=False),
        )
        log(FOOTHOLDS_TOUCHDOWN, rr.Points3D.from_fields(radii=[0.014], show_labels=False))
    if has_map:
        log(FIELD_REGIONS, rr.LineStrips3D.from_fields(colors=[REGION_COLOR], radii=[0.003]))
        log(FIELD_HEURISTIC, rr.Points3D.from_fields(radii=[0.009], show_labels=False))
        log(FIELD_PROJECTED, rr.Points3D.from_fields(radii=[0.013], show_labels=False))
        log(FIELD_PROJECTION, rr.Arrows3D.from_fields(colors=[PROJECTION_COLOR], radii=[0.003], show_labels=False))
    return tuple(entries)


def _static_chunks(root: str, styles: tuple, meshes: tuple) -> tuple[Any, ...]:
    """Return a recorder's static entries (:func:`_static_styles`, :func:`_mesh_entries`) as Rerun chunks.

    One chunk per entry, under the entity root ``root``, each entry's components in one static
    row (what ``log(path, archetype, static=True)`` sends); built once per process for each root
    and entries, and sent by every such recorder in one call.
    """
    for cached_root, cached_styles, cached_meshes, chunks in _STATIC_CHUNKS:
        if cached_root == root and cached_styles is styles and cached_meshes is meshes:  # (the entries are kept alive)
            return chunks
    from rerun.chunk import Chunk

    paths = [entity(REFERENCE_ROOT, path) if shared else entity(root, path) for shared, path, _ in styles]
    paths += [entity(root, path) for path, _ in meshes]
    archetypes = [archetype for *_, archetype in styles] + [archetype for _, archetype in meshes]
    chunks = tuple(
        Chunk.from_columns(
            path,
            indexes=[],
            columns=[batch.partition([len(batch.as_arrow_array())]) for batch in archetype.as_component_batches()],
        )
        for path, archetype in zip(paths, archetypes, strict=True)
    )
    _STATIC_CHUNKS.insert(0, (root, styles, meshes, chunks))
    del _STATIC_CHUNKS[8:]
    return chunks


# The static chunks of the last few recorder kinds, newest first: (root, styles, meshes, chunks).
_STATIC_CHUNKS: list[tuple[str, tuple, tuple, tuple[Any, ...]]] = []


def _mesh_entries(model, bodies: Sequence[tuple[int, str]]) -> tuple[tuple[str, Any], ...]:
    """Return each body's visual meshes (or its primitives without meshes) in the body frame: (entity path, archetype).

    Built (converted to Arrow) once per process for each robot geometry: every recorder of the
    same robot sends the same archetypes (:func:`_static_chunks`).
    """
    key = _geometry_key(model, bodies)
    for cached_key, entries in _MESHES:
        if cached_key == key:  # the same bodies and geometry, byte for byte
            return entries
    entries = _build_mesh_entries(model, bodies)
    _MESHES.insert(0, (key, entries))
    del _MESHES[4:]
    return entries


def _geometry_key(model, bodies: Sequence[tuple[int, str]]) -> tuple:
    """Return what the meshes are built from: the bodies and the bytes of their geoms and mesh data."""
    arrays = (
        model.geom_bodyid,
        model.geom_type,
        model.geom_dataid,
        model.geom_pos,
        model.geom_quat,
        model.geom_size,
        model.mesh_vertadr,
        model.mesh_vertnum,
        model.mesh_faceadr,
        model.mesh_facenum,
        model.mesh_normaladr,
        model.mesh_normalnum,
        model.mesh_vert,
        model.mesh_face,
        model.mesh_normal,
        model.mesh_facenormal,
    )
    return (tuple(bodies), tuple(a.shape for a in arrays), b"".join(np.ascontiguousarray(a).tobytes() for a in arrays))


# The mesh entries of the last few robot geometries, newest first: (geometry key, entries). Keys are
# compared byte for byte (a memory comparison costs less than hashing the mesh data).
_MESHES: list[tuple[tuple, tuple[tuple[str, Any], ...]]] = []


def _build_mesh_entries(model, bodies: Sequence[tuple[int, str]]) -> tuple[tuple[str, Any], ...]:
    import mujoco

    entries: list[tuple[str, Any]] = []
    mesh_type, box_type, sphere_type = (
        mujoco.mjtGeom.mjGEOM_MESH,
        mujoco.mjtGeom.mjGEOM_BOX,
        mujoco.mjtGeom.mjGEOM_SPHERE,
    )
    has_meshes = bool((model.geom_type == mesh_type).any())
    rot = np.empty(9)
    for body, name in bodies:
        body_path = f"{ROBOT}/{name}"
        positions, normals, triangles = [], [], []
        offset = 0
        for g in np.flatnonzero(model.geom_bodyid == body):
            rot_q = model.geom_quat[g]
            mujoco.mju_quat2Mat(rot, rot_q)
            geom_R = rot.reshape(3, 3)
            if model.geom_type[g] == mesh_type:
                m = model.geom_dataid[g]
                v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
                f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
                verts = model.mesh_vert[v0 : v0 + nv]
                faces = model.mesh_face[f0 : f0 + nf]
                n0, nn = model.mesh_normaladr[m], model.mesh_normalnum[m]
                face_normals = model.mesh_facenormal[f0 : f0 + nf]
                if nn == nv and np.array_equal(faces, face_normals):
                    vn = model.mesh_normal[n0 : n0 + nn]  # one normal per vertex
                else:  # normals per face corner: unshare the vertices
                    vn = model.mesh_normal[n0 : n0 + nn][face_normals.ravel()]
                    verts = verts[faces.ravel()]
                    faces = np.arange(3 * nf).reshape(nf, 3)
                positions.append(verts @ geom_R.T + model.geom_pos[g])
                normals.append(vn @ geom_R.T)
                triangles.append(faces + offset)
                offset += verts.shape[0]
            elif not has_meshes and model.geom_type[g] == box_type:
                entries.append(
                    (
                        f"{body_path}/box_{g}",
                        rr.Boxes3D(
                            centers=[model.geom_pos[g]],
                            half_sizes=[model.geom_size[g]],
                            quaternions=[rr.Quaternion(xyzw=np.roll(rot_q, -1))],
                            colors=[MESH_COLOR],
                            fill_mode="solid",
                        ),
                    )
                )
            elif not has_meshes and model.geom_type[g] == sphere_type:
                entries.append(
                    (
                        f"{body_path}/sphere_{g}",
                        rr.Ellipsoids3D(
                            centers=[model.geom_pos[g]],
                            half_sizes=[[model.geom_size[g][0]] * 3],
                            colors=[MESH_COLOR],
                            fill_mode="solid",
                        ),
                    )
                )
        if positions:
            entries.append(
                (
                    body_path,
                    rr.Mesh3D(
                        vertex_positions=np.concatenate(positions).astype(np.float32),
                        vertex_normals=np.concatenate(normals).astype(np.float32),
                        triangle_indices=np.concatenate(triangles).astype(np.uint32),
                        albedo_factor=MESH_COLOR,
                    ),
                )
            )
    return tuple(entries)


def _strips(points: np.ndarray) -> Any:
    """Return line strips of equal length, points (k, m, 3), as Rerun's Arrow array (float32, as Rerun stores them).

    What ``LineStrips3D.columns(strips=points)`` builds, without its loop over the strips in Python.
    """
    import pyarrow as pa

    k, m = points.shape[:2]
    flat = pa.array(np.ascontiguousarray(points, dtype=np.float32).reshape(-1))
    offsets = pa.array(np.arange(0, k * m + 1, m, dtype=np.int32))
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    return pa.ListArray.from_arrays(offsets, pa.FixedSizeListArray.from_arrays(flat, type=dtype.value_type), type=dtype)


class _ArrowBatch:
    """Values (n, ...) as a component's Arrow array: fixed-size float lists (``arrow_type``), plain values, or Arrow.

    What ``rr.ComponentColumn`` partitions: the columns an archetype's ``columns()`` builds, without
    the archetype's conversions and checks at every call (a flush sends some forty columns). Arrow
    shares the memory of ``values``, which Rerun encodes later: an array of their own, never a view
    of the buffered rows (overwritten by the next steps).
    """

    __slots__ = ("_values", "_type")

    def __init__(self, values: np.ndarray, arrow_type: Any = None) -> None:
        self._values, self._type = values, arrow_type

    def as_arrow_array(self) -> Any:
        import pyarrow as pa

        if isinstance(self._values, pa.Array):
            return self._values
        flat = pa.array(self._values.reshape(-1))
        return flat if self._type is None else pa.FixedSizeListArray.from_arrays(flat, type=self._type)


@functools.cache
def _transform_columns() -> tuple[tuple[Any, Any], tuple[Any, Any]]:
    """Return the (descriptor, Arrow type) of ``Transform3D.columns``' translation and quaternion columns."""
    columns = rr.Transform3D.columns(translation=np.zeros((1, 3)), quaternion=np.array([[0.0, 0.0, 0.0, 1.0]]))
    spec = {
        c.component_descriptor().component: (c.component_descriptor(), c.as_arrow_array().type.value_type)
        for c in columns
    }
    return spec["Transform3D:translation"], spec["Transform3D:quaternion"]


@functools.cache
def _scalars_descriptor() -> Any:
    (column,) = rr.Scalars.columns(scalars=np.zeros(1))
    return column.component_descriptor()


def _scalars(values: np.ndarray) -> list[Any]:
    """Return what ``rr.Scalars.columns(scalars=values)`` does for values (n,) or (n, k): one row of k per step."""
    values = np.array(values, dtype=np.float64)  # a copy: Rerun reads it later, the rows' buffer is reused
    k = math.prod(values.shape[1:])
    offsets = np.arange(0, values.size + 1, k, dtype=np.int32)
    return [rr.ComponentColumn(_scalars_descriptor(), _ArrowBatch(values), offsets=offsets)]


@functools.cache
def _column_spec(archetype: Any, fields: tuple[str, ...]) -> tuple[tuple[str, Any, Any, Any], ...]:
    """Return (field, descriptor, numpy dtype, Arrow type) of the columns ``archetype.columns`` builds of ``fields``.

    In the archetype's order; the Arrow type is that of a fixed-size list (a point, a vector), None for plain values.
    """
    import pyarrow as pa

    samples = {"positions": np.zeros((1, 3)), "origins": np.zeros((1, 3)), "vectors": np.zeros((1, 3))}
    samples["strips"] = np.zeros((1, 2, 3))
    columns = archetype.columns(**{field: samples.get(field, np.zeros(1, dtype=int)) for field in fields})
    by_name = {f"{archetype.__name__}:{field}": field for field in fields}
    spec = []
    for column in columns:
        descriptor = column.component_descriptor()
        value_type = column.as_arrow_array().type.value_type
        if isinstance(value_type, pa.FixedSizeListType):
            spec.append(
                (by_name[descriptor.component], descriptor, value_type.value_type.to_pandas_dtype(), value_type)
            )
        elif pa.types.is_list(value_type):  # line strips: handed over as Rerun's Arrow array (_strips)
            spec.append((by_name[descriptor.component], descriptor, None, None))
        else:
            spec.append((by_name[descriptor.component], descriptor, value_type.to_pandas_dtype(), None))
    return tuple(spec)


def _columns(archetype: Any, lengths: Sequence[int] | np.ndarray, **fields: np.ndarray) -> list[Any]:
    """Return what ``archetype.columns(**fields).partition(lengths)`` does (Points3D, Arrows3D, LineStrips3D).

    Without the archetype's conversions and checks at every call: points, vectors and class ids
    as arrays (copied: Rerun reads them later), line strips as :func:`_strips` builds them.
    """
    offsets = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return [
        rr.ComponentColumn(
            descriptor,
            _ArrowBatch(fields[field])
            if dtype is None
            else _ArrowBatch(np.array(fields[field], dtype=dtype), arrow_type),
            offsets=offsets,
        )
        for field, descriptor, dtype, arrow_type in _column_spec(archetype, tuple(sorted(fields)))
    ]


def _as_slice(mask: np.ndarray) -> slice | np.ndarray:
    """Return the rows ``mask`` (n,) selects as a slice when they follow each other (indexing then copies nothing)."""
    rows = np.flatnonzero(mask)
    if rows.size and rows[-1] - rows[0] + 1 == rows.size:
        return slice(int(rows[0]), int(rows[-1]) + 1)
    return mask


def _no_points(n: int) -> Any:
    """Return Points3D columns of ``n`` empty rows."""
    return _columns(rr.Points3D, np.zeros(n, dtype=int), positions=np.empty((0, 3)), class_ids=np.empty(0, dtype=int))


_UNKNOWN_POSE = (math.nan, math.nan, math.nan)
_ZERO3 = np.zeros(3)


# A logged step's plan in one float64 row (frames as in ``controllers.stack.StackSnapshot``): the
# columns in order, (name, shape per row; N = the MPC horizon). The native backend's
# ``recorder_plan_row`` (controllers/native/src/recorder_row.cpp) writes the same row.
PLAN_COLUMNS = (
    ("tick", ()),
    ("odom", (3,)),  # odometry pose x, y, yaw in o
    ("contacts", (N_LEGS,)),  # planned stance (1.0) now
    ("heuristic_o", (N_LEGS, 2)),  # heuristic (+ residual) touchdowns, o
    ("optimised_o", (N_LEGS, 2)),  # optimised touchdowns, o (footsteps variant)
    ("optimised_valid", (N_LEGS,)),  # which of them the swing uses (1.0)
    ("feet_o", (N_LEGS, 3)),  # desired foot-sphere centres, o (z above the ground)
    ("forces_mpc", (3 * N_LEGS,)),  # MPC forces, h
    ("forces_wbc", (3 * N_LEGS,)),  # WBC QP forces, h (the MPC's before a first tick)
    ("solve_tick", ()),  # tick of the applied solve, -1 before the first
    ("solve_odom", (3,)),  # reference pose x, y, yaw in o at that solve
    ("mpc_iterations", ()),
    ("mpc_solve_time", ()),  # s, wall clock of the last solve
    ("mpc_failures", ()),  # failures in the episode so far
    ("predicted", ("N", 3)),  # the applied solution's CoM x_1..x_N, MPC frame
    ("solution_footholds", ("N", N_LEGS, 3)),  # its contact points, MPC frame
)
# What a logged step reads before the env step (``recorder_heuristic_row``): the heuristic
# touchdowns alone (h before the step), s to each foot's next touchdown, the clipped reference wz.
HEURISTIC_COLUMNS = (("heuristic_base", (N_LEGS, 2)), ("time_to_touchdown", (N_LEGS,)), ("turn_rate", ()))
_FLAGS = ("contacts", "optimised_valid")


def _layout(columns, horizon: int) -> dict[str, tuple[int, tuple[int, ...]]]:
    """Return name -> (first column, shape) of a row layout."""
    out, start = {}, 0
    for name, shape in columns:
        shape = tuple(horizon if d == "N" else d for d in shape)
        out[name] = (start, shape)
        start += math.prod(shape)
    return out


_SOLVE_TICK = _layout(PLAN_COLUMNS, 0)["solve_tick"][0]


def _plan_row(core, row: np.ndarray, horizon: int) -> str:
    """Write a tick core's plan and counters into ``row`` (PLAN_COLUMNS); return the MPC status."""
    plan = core.plan()
    counters = core.counters()
    forces_wbc = plan.forces_mpc_h if plan.tick == 0 or plan.forces_wbc_h is None else plan.forces_wbc_h
    applied = plan.applied
    has = applied is not None and applied.solve_tick >= 0
    parts = [
        [plan.tick, plan.odom_xy[0], plan.odom_xy[1], plan.odom_yaw],
        plan.contacts,
        plan.heuristic_targets_o,
        plan.opt_targets_o,
        plan.opt_valid,
        plan.feet_desired_o,
        plan.forces_mpc_h,
        forces_wbc,
        [applied.solve_tick, applied.odom_xy[0], applied.odom_xy[1], applied.yaw_ref] if has else [-1, 0, 0, 0],
        [counters["mpc_iterations"], counters["mpc_solve_time"], counters["mpc_failures"]],
    ]
    if has:
        if applied.states.shape[0] != horizon:
            raise ValueError(
                f"a solution of {horizon} nodes expected (the stack's horizon), got {applied.states.shape[0]}"
            )
        parts += [applied.states[:, 0:3], applied.footholds]
    flat = np.concatenate([np.asarray(part, dtype=float).ravel() for part in parts])
    row[: flat.size] = flat
    return str(counters["mpc_status"])


# Rows allocated at first, up to a flush's (the buffer doubles when full, copying the rows): room
# for a 20 s episode at 50 Hz, without zeroing megabytes for a short one.
ROWS_FIRST_CAPACITY = 1024
SOLVE_SLOTS = 4  # steps whose start pose is kept for the solves they may have run
CONTACT_SLOTS = 16  # MuJoCo contacts a row keeps the geoms of (more: only the touching feet are kept)


class _Rows:
    """The buffered steps: preallocated arrays, row k = the k-th logged step.

    Rows ``[:n]`` are valid; the arrays grow (doubled) if a buffer ever outgrows its capacity.
    World frame and MuJoCo conventions as read (quaternions wxyz), the stack's plan in its own
    frames (o, h: module docstring) in ``plan`` (PLAN_COLUMNS), SI units. A row is written ahead
    by the step it logs (what is read before the env step, at :meth:`reserve`'s index, e.g.
    ``heuristic``: HEURISTIC_COLUMNS) and filled after it (:meth:`next_row`). What MuJoCo and
    the env's info hold after the step lands in one block, ``state`` (STATE_COLUMNS: one copy
    per step), read through views of its columns (``xpos``, ``xquat``, ...).
    """

    def __init__(self, capacity: int, n_bodies: int, n_actuators: int, n_actions: int, horizon: int) -> None:
        self.n = 0
        self._plan = _layout(PLAN_COLUMNS, horizon)
        self._heuristic = _layout(HEURISTIC_COLUMNS, horizon)
        # The state block's columns, in the order a step copies them (_state_sources).
        self._state = _layout(
            (
                ("xpos", (n_bodies, 3)),  # body positions, m
                ("xquat", (n_bodies, 4)),  # body orientations, wxyz
                ("base", (7,)),  # base position, quaternion wxyz
                ("torque", (n_actuators,)),  # Nm
                ("feet", (N_LEGS, 3)),  # foot-sphere centres, m
                ("velocity", (3,)),  # measured vx, vy (yaw frame), wz
                ("command", (3,)),  # reference vx, vy, wz
            ),
            horizon,
        )
        self._shapes: dict[str, tuple[tuple[int, ...], Any]] = {
            "time": ((), float),  # sim_time, s
            "state": ((sum(math.prod(shape) for _, shape in self._state.values()),), float),
            "ref_pose": ((3,), float),  # reference x, y, yaw without a controller
            # With a controller: the step's start (the base's ground pose, the heuristic and the action) ...
            "pre_pose": ((3,), float),  # base ground pose x, y, yaw before the step
            "has_pending": ((), bool),  # whether the heuristic and action were read before the step
            "heuristic": ((sum(math.prod(shape) for _, shape in self._heuristic.values()),), float),
            "action": ((n_actions,), float),  # the env's action (residuals in [-1, 1] before the clip)
            # ... the stack's plan after it ...
            "plan": ((sum(math.prod(shape) for _, shape in self._plan.values()),), float),
            "solve_pose": ((3,), float),  # base ground pose before the step that ran the applied solve, NaN if not seen
            # ... and the simulator's contacts: the geoms of each contact (pairs), -1 after the last.
            "contacts": ((CONTACT_SLOTS, 2), np.int32),
        }
        self.capacity = 0
        self._allocate(capacity)
        self.start()

    def _allocate(self, capacity: int) -> None:
        for name, (shape, dtype) in self._shapes.items():
            old = getattr(self, name, None)
            array = np.zeros((capacity, *shape), dtype=dtype)
            if old is not None:
                array[: self.n] = old[: self.n]
            setattr(self, name, array)
        for name, (start, shape) in self._state.items():
            block = self.state[:, start : start + math.prod(shape)]
            setattr(self, name, np.reshape(block, (capacity, *shape), copy=False))
        self.contacts[self.n :] = -1
        self.capacity = capacity

    def columns(self, n: int, which: str) -> SimpleNamespace:
        """Return the named columns of rows ``[:n]`` of ``plan`` or ``heuristic``, shaped (n, ...); flags as bool."""
        layout, flat = (self._plan, self.plan) if which == "plan" else (self._heuristic, self.heuristic)
        out = {}
        for name, (start, shape) in layout.items():
            view = flat[:n, start : start + math.prod(shape)].reshape(n, *shape)
            out[name] = view > 0.5 if name in _FLAGS else view
        return SimpleNamespace(**out)

    def measured(self, n: int, foot_geoms: np.ndarray) -> np.ndarray:
        """Return the measured contacts (n, 4) of rows ``[:n]``: whether each foot's geom is in a contact."""
        return (self.contacts[:n].reshape(n, -1, 1) == foot_geoms).any(axis=1)

    def start(self) -> None:
        """Start an empty buffer (the arrays are kept: rows are overwritten from the first)."""
        self.contacts[: self.n] = -1
        self.n = 0
        self.regions: list = []  # the foothold regions the stack held at each row (h, or None)

    def reserve(self) -> int:
        """Return the index of the next row, with room for it."""
        if self.n == self.capacity:
            self._allocate(2 * self.capacity)
        return self.n

    def next_row(self) -> int:
        """Return the index of a new row."""
        i = self.reserve()
        self.n = i + 1
        return i


class _Poses:
    """Planar poses (x, y, yaw) of many rows, arrays (n,): map frame points to the parent frame."""

    __slots__ = ("x", "y", "yaw")

    def __init__(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> None:
        self.x, self.y, self.yaw = np.asarray(x, float), np.asarray(y, float), np.asarray(yaw, float)

    def rotate(self, v: np.ndarray) -> np.ndarray:
        """Return vectors v (n, ..., 2 or 3) turned by each row's yaw (z kept)."""
        extra = (None,) * (v.ndim - 2)
        c, s = np.cos(self.yaw)[(slice(None), *extra)], np.sin(self.yaw)[(slice(None), *extra)]
        out = v.copy()
        out[..., 0] = c * v[..., 0] - s * v[..., 1]
        out[..., 1] = s * v[..., 0] + c * v[..., 1]
        return out

    def transform(self, xy: np.ndarray, z: np.ndarray | float = 0.0) -> np.ndarray:
        """Return points (n, k, 3) of frame points xy (n, k, 2) at heights z (n, k) or a scalar."""
        shape = xy.shape[:-1]
        out = np.empty((*shape, 3))
        out[..., :2] = self.rotate(xy)
        extra = (None,) * (len(shape) - 1)
        out[..., 0] += self.x[(slice(None), *extra)]
        out[..., 1] += self.y[(slice(None), *extra)]
        out[..., 2] = z
        return out

    def compose(self, other: _Poses) -> _Poses:
        """Return self ∘ other, row by row."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return _Poses(self.x + c * other.x - s * other.y, self.y + s * other.x + c * other.y, self.yaw + other.yaw)

    def inverse(self) -> _Poses:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return _Poses(-(c * self.x + s * self.y), s * self.x - c * self.y, -self.yaw)

    def select(self, mask: np.ndarray) -> _Poses:
        return _Poses(self.x[mask], self.y[mask], self.yaw[mask])


def _foot_radius() -> float:
    from controllers.robot import FOOT_RADIUS

    return FOOT_RADIUS
