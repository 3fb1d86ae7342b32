"""solo_gym.recorder: runs logged to Rerun and read back with Rerun's own reader (real env, real rerun)."""

from __future__ import annotations

import importlib
import json
import math
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from native_support import require_native_or_skip  # tests/native_support.py
from processes import (  # tests/processes.py
    alive,
    children,
    clean_up,
    listening_addresses,
    run_script,
    start_python,
    wait_until,
)

import solo_gym
from controllers.robot import FOOT_FRAMES
from solo_gym import recorder as rec_mod

rr = pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'solo-gym[viz]')")
from rerun.chunk import RrdReader  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
N_STEPS = 40  # 0.8 s of the "straight" scenario at 50 Hz
ROW_ID = "rerun.controls.RowId"  # rerun's id of a row: unique to each send


class Recording:
    """An .rrd read back with rerun.chunk.RrdReader: temporal rows and static values per entity."""

    def __init__(self, path: Path) -> None:
        reader = RrdReader(path)
        self.blueprints = reader.blueprints()
        store = reader.store()
        self.schema = store.schema()
        self.entities = set(self.schema.entity_paths())
        self.static: dict[tuple[str, str], list] = {}
        temporal: dict[str, list[tuple[int, dict]]] = {}
        for chunk in store.stream().to_chunks():
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if chunk.is_static:
                for name in names:
                    self.static[(chunk.entity_path, name)] = batch.column(name).to_pylist()
                continue
            if "sim_time" not in names:
                continue
            times = batch.column("sim_time").cast("int64").to_pylist()
            columns = {name: batch.column(name).to_pylist() for name in names if name != "sim_time"}
            columns["sim_time"] = times  # nanoseconds
            for i, t in enumerate(times):
                temporal.setdefault(chunk.entity_path, []).append((t, {k: v[i] for k, v in columns.items()}))
        self.rows = {entity: [row for _, row in sorted(rows, key=lambda r: r[0])] for entity, rows in temporal.items()}

    def column(self, entity: str, component: str) -> list:
        """Return the values of ``component`` (e.g. "Points3D:positions") over time, nulls dropped."""
        return [row[component] for row in self.rows.get("/" + entity, []) if row.get(component) is not None]

    def single(self, entity: str, component: str) -> np.ndarray:
        """Return the one instance per row of ``component`` (e.g. a Transform3D translation), stacked."""
        return np.array([row[0] for row in self.column(entity, component)])

    def times(self, entity: str) -> np.ndarray:
        """Return the sim_time (s) of each row of ``entity``."""
        return np.array([row["sim_time"] for row in self.rows["/" + entity]], dtype=float) / 1e9


def run(path: Path, n_steps: int = N_STEPS, **kwargs):
    """Record a seeded rollout with zero actions; return the recorder after close and the last info."""
    options = {"flush_every": 16, **kwargs.pop("recorder", {})}
    env = rec_mod.RerunRecorder(gym.make(solo_gym.ENV_ID, **kwargs), path=str(path), **options)
    env.reset(seed=3)
    info = {}
    for _ in range(n_steps):
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        if terminated or truncated:
            break
    env.close()
    return env, info


@pytest.fixture(scope="module")
def controller_recording(tmp_path_factory):
    """A short run of the footsteps variant saved to .rrd."""
    path = tmp_path_factory.mktemp("rrd") / "footsteps.rrd"
    env, info = run(path, controller="footsteps", command="straight")
    assert info["termination"] is None
    return Recording(path)


def test_saved_run_has_robot_meshes_and_poses(controller_recording):
    rec = controller_recording
    assert rec.blueprints, "the default blueprint must be saved with the recording"
    for body in ("base_link", "FL_UPPER_LEG", "HR_LOWER_LEG"):
        entity = f"world/robot/{body}"
        vertices = rec.static[("/" + entity, "Mesh3D:vertex_positions")][0]
        triangles = rec.static[("/" + entity, "Mesh3D:triangle_indices")][0]
        assert len(vertices) > 100 and len(triangles) > 100
        translations = rec.column(entity, "Transform3D:translation")
        assert len(translations) == N_STEPS + 1  # the reset and every step
        assert len(rec.column(entity, "Transform3D:quaternion")) == N_STEPS + 1
    base = rec.single("world/robot/base_link", "Transform3D:translation")
    assert 0.18 < base[-1, 2] < 0.30  # standing height, metres
    times = rec.times("world/robot/base_link")
    np.testing.assert_allclose(np.diff(times), 0.02, atol=1e-9)


def test_recordings_of_one_process_each_hold_the_whole_static_content(tmp_path):
    """The styles and meshes are built once per process and sent by every recorder: a second
    recording holds all that the first one does (nothing of it is used up by the first)."""
    rec_mod._STATIC_CHUNKS.clear()
    paths = [tmp_path / "first.rrd", tmp_path / "second.rrd"]
    for path in paths:
        run(path, n_steps=2, controller="linear", command="straight")
    assert len(rec_mod._STATIC_CHUNKS) == 1  # built for the first, reused by the second
    first, second = (
        {
            key: value
            for key, value in Recording(path).static.items()
            if key[1] != ROW_ID and not key[0].startswith("/__")
        }
        for path in paths
    )
    assert first == second
    for entity, component in (
        ("/world/robot/base_link", "Mesh3D:vertex_positions"),
        ("/world/robot/HR_FOOT", "Mesh3D:triangle_indices"),
        ("/plots/joint_torque", "SeriesLines:names"),
        ("/world/forces/wbc", "Arrows3D:colors"),
    ):
        assert len(second[(entity, component)][0]) > 0, (entity, component)


def test_saved_run_has_plan_forces_and_prediction(controller_recording):
    rec = controller_recording
    heuristic = rec.column("world/footholds/heuristic", "Points3D:positions")
    assert len(heuristic) == N_STEPS + 1 and all(len(row) == 4 for row in heuristic)
    assert rec.column("world/footholds/mpc", "Points3D:positions")[-1]
    # The footsteps variant optimises the touchdowns of the swing feet.
    assert any(len(row) for row in rec.column("world/footholds/optimised", "Points3D:positions"))
    for entity in ("world/forces/mpc", "world/forces/wbc"):
        vectors = np.array(rec.column(entity, "Arrows3D:vectors")[-1])
        assert vectors.shape == (4, 3)
        # Stance feet carry the weight: about m g in total (arrows are FORCE_SCALE m/N).
        total_fz = vectors[:, 2].sum() / rec_mod.FORCE_SCALE
        assert 12.0 < total_fz < 45.0
    strip = np.array(rec.column("world/mpc/predicted_com", "LineStrips3D:strips")[-1][0])
    assert strip.shape == (24, 3)  # one gait period of 20 ms nodes
    base = rec.single("world/robot/base_link", "Transform3D:translation")[-1]
    assert np.linalg.norm(strip[0, :2] - base[:2]) < 0.08  # the prediction starts at the robot
    assert np.all((strip[:, 2] > 0.15) & (strip[:, 2] < 0.35))


def test_footholds_and_desired_feet_are_drawn_at_the_feet(controller_recording):
    rec = controller_recording
    desired = np.array(rec.column("world/feet/desired", "Points3D:positions")[-1])
    feet = np.array([rec.single(f"world/robot/{name}", "Transform3D:translation")[-1] for name in FOOT_FRAMES])
    planned = np.array(rec.column("plots/contacts/planned", "Scalars:scalars")[-1])
    stance = planned - np.floor(planned) > 0.5  # foot FL..HR plotted at 3..0 (+ 0.8 in stance)
    assert stance.any()
    # Stance feet stay where they are: the plan in the world must sit on the robot's feet.
    np.testing.assert_allclose(desired[stance], feet[stance], atol=0.03)


def test_plots_have_the_time_series(controller_recording):
    rec = controller_recording
    for entity in ("plots/velocity/vx", "plots/velocity/vy", "plots/velocity/wz"):
        values = np.array(rec.column(entity, "Scalars:scalars"))
        assert values.shape == (N_STEPS + 1, 2)  # measured, reference
    assert np.array(rec.column("plots/joint_torque", "Scalars:scalars")).shape == (N_STEPS + 1, 12)
    solve_ms = np.array(rec.column("plots/mpc/solve_time_ms", "Scalars:scalars")).ravel()
    assert solve_ms[-1] > 0.0
    assert np.array(rec.column("plots/mpc/success", "Scalars:scalars")).ravel()[-1] == 1.0
    assert len(rec.column("plots/contacts/measured", "Scalars:scalars")[-1]) == 4
    assert rec.column("log/mpc_status", "TextLog:text")
    names = rec.static[("/plots/velocity/vx", "SeriesLines:names")][0]
    assert names == ["vx measured", "vx reference"]


def test_paths_start_at_the_robot(controller_recording):
    rec = controller_recording
    base = np.array(rec.column("world/trajectory/base", "LineStrips3D:strips"))[:, 0]  # (rows, 2, 3)
    ref = np.array(rec.column("world/trajectory/reference", "LineStrips3D:strips"))[:, 0]
    start = rec.single("world/robot/base_link", "Transform3D:translation")[0]
    np.testing.assert_allclose(ref[0, 0, :2], start[:2], atol=1e-6)
    np.testing.assert_allclose(base[0, 0, :2], start[:2], atol=1e-6)
    # Consecutive segments join into one path.
    np.testing.assert_allclose(base[1:, 0], base[:-1, 1])


@pytest.mark.parametrize("variant", ["linear", "nonlinear"])
def test_other_variants_record_their_plan(tmp_path, variant):
    path = tmp_path / f"{variant}.rrd"
    run(path, n_steps=15, controller=variant, command="s-turn")
    rec = Recording(path)
    assert "/world/footholds/optimised" not in rec.entities  # only the footsteps variant optimises
    for entity in ("world/footholds/heuristic", "world/footholds/mpc", "world/forces/wbc"):
        assert len(rec.rows["/" + entity]) == 16
    assert rec.column("world/mpc/predicted_com", "LineStrips3D:strips")[-1]


def test_without_controller_episodes_follow_each_other(tmp_path):
    path = tmp_path / "joint.rrd"
    env = rec_mod.RerunRecorder(
        gym.make(solo_gym.ENV_ID, command=lambda t: (0.3, 0.0, 0.5), episode_duration=0.2), path=str(path), every=2
    )
    for seed in (0, 1):
        env.reset(seed=seed)
        truncated = False
        while not truncated:
            _, _, terminated, truncated, _ = env.step(np.zeros(12))
            assert not terminated
    env.close()
    rec = Recording(path)
    assert "/world/forces/mpc" not in rec.entities
    times = rec.times("world/robot/base_link")
    assert np.all(np.diff(times) > 0)  # the second episode comes after the first on sim_time
    # Per episode: the reset, steps 2, 4, ... and the last one: 1 + 5 rows (10 steps, every 2).
    assert len(times) == 2 * 6
    ref = np.array(rec.column("world/trajectory/reference", "LineStrips3D:strips"))[:, 0]
    # The reference integrates the command: 0.3 m/s for 0.2 s, turning at 0.5 rad/s.
    assert 0.05 < np.linalg.norm(ref[5, 1, :2] - ref[0, 0, :2]) < 0.07


def _record_with_state(path: Path, flush_every: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Record a seeded linear walk; return, after each step, the base position and the FL touchdown target.

    Both read from the env itself (MuJoCo, the stack's snapshot), in the world: the target is the
    snapshot's h target placed on the base's ground pose (x, y, yaw; z = 0 on the floor).
    """
    env = rec_mod.RerunRecorder(
        gym.make(solo_gym.ENV_ID, controller="linear", command="straight"), path=str(path), flush_every=flush_every
    )
    env.reset(seed=3)
    physics, stack = env.unwrapped.physics, env.unwrapped.stack
    seen = []
    for _ in range(N_STEPS):
        env.step(np.zeros(env.action_space.shape))
        x, y, _, w, qx, qy, qz = physics.data.qpos[0:7]
        yaw = np.arctan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        c, s = np.cos(yaw), np.sin(yaw)
        hx, hy = stack.snapshot().touchdown_heuristic_h[0]
        seen.append((physics.data.xpos[1].copy(), np.array([x + c * hx - s * hy, y + s * hx + c * hy, 0.0])))
    env.close()
    return seen


@pytest.mark.parametrize("variant", ["linear", "footsteps"])
def test_native_rows_equal_the_rows_written_from_the_stack_plan(variant):
    """The native stack's one-call rows (controllers/native/src/recorder_row.cpp) hold PLAN_COLUMNS and
    HEURISTIC_COLUMNS in the recorder's order: equal to the rows written from its plan() in Python."""
    require_native_or_skip()
    env = gym.make(solo_gym.ENV_ID, controller=variant, command="straight", backend="native")
    env.reset(seed=1)
    stack = env.unwrapped.stack
    horizon = stack.config.mpc.horizon
    width = rec_mod._layout(rec_mod.PLAN_COLUMNS, horizon)["solution_footholds"][0] + horizon * 12
    plan, heuristic = np.full((2, width), np.nan), np.full((2, 13), np.nan)
    command = np.array([0.3, 0.05, 0.2])
    for step in range(12):  # standing, then walking with solutions applied
        plan[:] = heuristic[:] = np.nan
        assert stack.core.write_plan_row(plan, 0, horizon) == rec_mod._plan_row(stack.core, plan[1], horizon)
        np.testing.assert_array_equal(plan[0], plan[1], err_msg=f"step {step}")
        stack.core.write_heuristic_row(command, heuristic, 0)
        features = stack.footstep_features(command)
        heuristic[1] = np.concatenate([features.heuristic_h.ravel(), features.time_to_touchdown, [features.command[2]]])
        np.testing.assert_array_equal(heuristic[0], heuristic[1], err_msg=f"step {step}")
        env.step(np.zeros(env.action_space.shape))
    env.close()


def test_columns_sent_at_once_hold_what_each_step_sends_alone(tmp_path, monkeypatch):
    """All rows in one columnar send (at close) = a send per step, value for value, and the env's values."""
    monkeypatch.setattr(rec_mod, "ROWS_FIRST_CAPACITY", 4)  # the one send's buffer grows (doubled) as it fills
    seen = _record_with_state(tmp_path / "once.rrd", flush_every=10 * N_STEPS)
    _record_with_state(tmp_path / "each.rrd", flush_every=1)
    once, each = Recording(tmp_path / "once.rrd"), Recording(tmp_path / "each.rrd")
    assert once.entities == each.entities
    wall_clock = "/plots/mpc/solve_time_ms"  # the only value that differs between two runs
    assert set(once.rows) == set(each.rows) and wall_clock in once.rows
    for entity in once.rows:
        if entity != "/log/mpc_status":  # a line when the status changes
            assert len(once.rows[entity]) == N_STEPS + 1, entity  # the reset and every step
        if entity != wall_clock:  # rows compared without rerun's own row ids
            values = [
                [{k: v for k, v in row.items() if k != ROW_ID} for row in rec.rows[entity]] for rec in (once, each)
            ]
            assert values[0] == values[1], entity
    base = once.single("world/robot/base_link", "Transform3D:translation")
    target = np.array(once.column("world/footholds/heuristic", "Points3D:positions"))[:, 0]  # FL
    for step in (0, 7, 20, N_STEPS - 1):
        row = step + 1  # row 0: the reset
        np.testing.assert_allclose(base[row], seen[step][0], atol=1e-6)  # float32 in the recording
        np.testing.assert_allclose(target[row], seen[step][1], atol=1e-6)


def test_missing_rerun_gives_install_hint_and_env_still_works(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)
    monkeypatch.setitem(sys.modules, "rerun.blueprint", None)
    try:
        module = importlib.reload(rec_mod)  # importing must work without rerun
        env = gym.make(solo_gym.ENV_ID)
        with pytest.raises(ImportError, match=r"pip install 'solo-gym\[viz\]'"):
            module.RerunRecorder(env, path="unused.rrd")
        env.reset(seed=0)
        env.step(np.zeros(12))
        env.close()
    finally:
        monkeypatch.undo()
        importlib.reload(rec_mod)
    assert rec_mod.rr is not None


def test_bad_arguments_are_rejected(tmp_path):
    env = gym.make(solo_gym.ENV_ID)
    with pytest.raises(ValueError, match="somewhere"):
        rec_mod.RerunRecorder(env)
    with pytest.raises(ValueError, match="every"):
        rec_mod.RerunRecorder(env, path=str(tmp_path / "a.rrd"), every=0)
    with pytest.raises(TypeError, match="Solo12"):
        rec_mod.RerunRecorder(gym.make("CartPole-v1"), path=str(tmp_path / "b.rrd"))
    with pytest.raises(FileNotFoundError):
        rec_mod.view(str(tmp_path / "missing.rrd"))
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="cannot write a recording to .*a-file/run.rrd.*is a file, not a folder"):
        rec_mod.RerunRecorder(env, path=str(blocker / "run.rrd"))
    with pytest.raises(ValueError, match="got the directory"):
        rec_mod.RerunRecorder(env, path=str(tmp_path))
    with pytest.raises(ValueError, match="expected a path to an .rrd file"):
        rec_mod.RerunRecorder(env, path="", serve=True)
    assert list(tmp_path.iterdir()) == [blocker]  # nothing created


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a display is assumed elsewhere")
def test_viewer_needs_a_display(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="serve=True"):
        rec_mod.RerunRecorder(gym.make(solo_gym.ENV_ID), spawn=True)
    path = _small_recording(tmp_path / "x.rrd")
    with pytest.raises(RuntimeError, match="web=True"):
        rec_mod.view(str(path))


def _small_recording(path: Path) -> Path:
    """Write a short valid recording (one point per frame) to ``path``."""
    rec = rr.RecordingStream("solo_gym_test")
    rec.save(str(path))
    for i in range(20):
        rec.set_time("frame", sequence=i)
        rec.log("points", rr.Points3D([[0.0, 0.0, 0.01 * i]]))
    rec.flush()
    rec.disconnect()
    return path


# A writer killed after its data reached the file: no closing footer, the data readable.
KILLED_WRITER = """
import os, sys
import rerun as rr
rec = rr.RecordingStream("solo_gym_test")
rec.save(sys.argv[1])
for i in range(20):
    rec.set_time("frame", sequence=i)
    rec.log("points", rr.Points3D([[0.0, 0.0, 0.01 * i]]))
rec.flush()
os.kill(os.getpid(), 9)
"""


def test_check_recording_accepts_what_the_viewer_can_show(tmp_path):
    rec_mod.check_recording(_small_recording(tmp_path / "good.rrd"))
    killed = tmp_path / "killed.rrd"
    subprocess.run([sys.executable, "-c", KILLED_WRITER, str(killed)], check=False, timeout=120)
    assert killed.stat().st_size > 0
    rec_mod.check_recording(killed)


def test_check_recording_refuses_files_the_viewer_would_show_empty(tmp_path):
    good = _small_recording(tmp_path / "good.rrd").read_bytes()
    empty_rec = rr.RecordingStream("solo_gym_test")
    empty_rec.save(str(tmp_path / "nothing.rrd"))  # a recording nothing was logged to
    empty_rec.flush()
    empty_rec.disconnect()
    bad = {
        "empty.rrd": b"",
        "text.rrd": b"not a recording\n" * 10,
        "header-then-garbage.rrd": good[:16] + bytes(range(256)) * 8,
        "cut.rrd": good[: len(good) // 2],
    }
    for name, content in bad.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ValueError, match="is not a readable Rerun recording"):
            rec_mod.check_recording(tmp_path / name)
    with pytest.raises(ValueError, match="without recorded data"):
        rec_mod.check_recording(tmp_path / "nothing.rrd")
    with pytest.raises(FileNotFoundError, match="expected an existing .rrd file"):
        rec_mod.check_recording(tmp_path / "missing.rrd")
    with pytest.raises(ValueError, match="is not a readable Rerun recording"):
        rec_mod.view(str(tmp_path / "text.rrd"), web=True)  # before any server starts


def _ports(url: str) -> tuple[int, int]:
    """Return the (web viewer, gRPC) ports of a web viewer address."""
    web_port = int(url.split(":")[2].split("?")[0])
    grpc_port = int(url.rsplit("%3A", 1)[1].split("%2F")[0])
    return web_port, grpc_port


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/net/tcp")
def test_web_viewer_is_served_on_localhost_only(tmp_path):
    env = rec_mod.RerunRecorder(gym.make(solo_gym.ENV_ID), serve=True, path=str(tmp_path / "w.rrd"))
    try:
        env.reset(seed=0)
        env.step(np.zeros(12))
        url = env.web_url
        assert url.startswith("http://127.0.0.1:")
        ports = _ports(url)
        for port in ports:
            assert listening_addresses(port) == {"0100007F"}  # 127.0.0.1, nothing else
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200
    finally:
        env.close()
    # The server started here stops with the recorder.
    assert wait_until(lambda: not any(listening_addresses(port) for port in ports))


# A process serving a recording, then ending as told (argv[1]); prints the address and the server's pid.
SERVING = """
import sys, time
import gymnasium as gym
import solo_gym
from solo_gym.recorder import RerunRecorder
env = RerunRecorder(gym.make(solo_gym.ENV_ID), serve=True)
env.reset(seed=0)
print(env.web_url, env._server.pid, flush=True)
if sys.argv[1] == "exception":
    sys.stdin.readline()
    raise RuntimeError("an uncaught error, no close()")
time.sleep(600)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM", "SIGINT", "exception"])
def test_web_viewer_server_dies_with_the_process(how):
    proc = start_python(SERVING, how)
    servers: list[int] = []
    try:
        line = proc.stdout.readline().split()
        assert len(line) == 2, proc.stderr.read()
        url, tether_pid = line[0], int(line[1])
        ports = _ports(url)
        servers = [tether_pid, *children(tether_pid)]  # the tether and the rerun server under it
        assert len(servers) == 2 and all(listening_addresses(port) for port in ports)
        if how == "exception":
            proc.stdin.write("\n")
            proc.stdin.flush()
        else:
            proc.send_signal(getattr(signal, how))
        proc.wait(timeout=60)
        assert wait_until(lambda: not any(alive(pid) for pid in servers)), f"the server outlived the process ({how})"
        assert not any(listening_addresses(port) for port in ports)
    finally:
        clean_up(proc, servers)


def test_bench_script_runs():
    result = run_script("bench_recorder.py", "--duration", "0.2", "--repeats", "1", "--json")
    assert "backend=native" in result.stderr  # --json: the table goes to stderr
    assert "recorder share of the whole call" in result.stderr
    figures = json.loads(result.stdout)
    assert figures["backend"] == "native" and figures["rrd_bytes"] > 0
    for side in ("plain", "recorded"):
        assert all(math.isfinite(s) and s > 0 for s in figures["seconds"][side].values()), side
    assert all(math.isfinite(q) for quartiles in figures["share"].values() for q in quartiles)
    for part in ("construction", "steps", "close"):  # the recorder's own CPU time, measured inside
        share = figures["own_share"][part][1]
        assert math.isfinite(share) and share > 0, part
    # The recorder only watches: the recorded episode is the plain one, metric for metric.
    (episode,) = figures["episode_metrics"]
    assert episode["recorded"] == episode["plain"]
    assert episode["plain"]["termination"] == "time_limit"
