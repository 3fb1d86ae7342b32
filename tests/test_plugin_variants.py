"""Your own MPC variant by name: register() or a package's entry point, on both stack backends,
through gym.make, compare's worker processes and Ray tasks; a registration that cannot work is
named with what is wrong."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from mpc_problems import robot, standing_measurement  # tests/mpc_problems.py
from native_support import require_native_or_skip  # tests/native_support.py
from processes import ROOT  # tests/processes.py

import controllers.mpc
import solo_gym
from controllers.config import StackConfig
from controllers.mpc.examples import SteadyLinearMPC
from controllers.mpc.linear import LinearMPC
from controllers.stack import ControlStack
from solo_gym.compare import check_variant_available, load_records, run_compare

EXAMPLE = "controllers.mpc.examples:SteadyLinearMPC"
DURATION = 0.6  # seconds per compare episode: 30 MPC periods


class ShortLinearMPC(LinearMPC):
    """The linear MPC over half a gait period (12 nodes), a registered variant declaring its horizon."""

    solve_latency = 0.004  # seconds
    optimises_footsteps = False
    horizon = 12  # nodes


class Undeclared(LinearMPC):
    """A variant that says nothing about its solve delay (and the stack's config names it not)."""

    optimises_footsteps = False


class NotAVariant:
    """Has the declarations but no solve."""

    optimises_footsteps = False
    solve_latency = 0.002

    @classmethod
    def from_body(cls, config, body):
        return cls()


@pytest.fixture
def registry(monkeypatch):
    """A registry of this test's own: what it registers is gone afterwards."""
    monkeypatch.setattr(controllers.mpc, "VARIANTS", dict(controllers.mpc.VARIANTS))
    monkeypatch.setattr(controllers.mpc, "_origins", dict(controllers.mpc._origins))
    monkeypatch.setattr(controllers.mpc, "_broken", dict(controllers.mpc._broken))
    return controllers.mpc


def plugin_site(tmp_path, entry_points: str) -> str:
    """Write a tiny installed package (a module and its .dist-info) into a folder; return the folder."""
    site = tmp_path / "site"
    package = site / "solo_plugin_demo"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "variants.py").write_text(
        textwrap.dedent(
            '''
            from controllers.mpc.examples import SteadyLinearMPC


            class DemoMPC(SteadyLinearMPC):
                """The example variant under the package's own name, a 4 ms solve delay."""

                solve_latency = 0.004
            '''
        )
    )
    info = site / "solo_plugin_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: solo-plugin-demo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[solo_gym.mpc_variants]\n{entry_points}\n")
    return str(site)


@pytest.mark.parametrize("backend", ["python", "native"])
def test_a_registered_variant_runs_its_period_in_python_with_its_declared_delay_and_horizon(registry, backend):
    if backend == "native":
        require_native_or_skip()
    registry.register("short", f"{__name__}:ShortLinearMPC")
    stack = ControlStack(robot(), "short", backend=backend)
    assert isinstance(stack.mpc, ShortLinearMPC)
    assert stack.latency_ticks == 4 and stack.config.mpc.horizon == 12
    assert StackConfig().mpc.horizon == 24  # the paper's config is untouched
    stack.reset(standing_measurement())
    for _ in range(3 * stack.config.mpc_every):
        stack.tick(standing_measurement(), np.array([0.2, 0.0, 0.0]))
    assert stack.mpc_solves == 3 and stack.mpc_failures == 0
    assert stack.snapshot().predicted_states.shape == (12, 12)
    if backend == "native":
        assert not stack.core.solves_mpc  # the C++ core leaves the period to Python


def test_gym_make_builds_a_registered_variant_and_its_weights_change_the_walk(registry):
    registry.register("steady", EXAMPLE)
    speeds = {}
    for name in ("linear", "steady"):
        env = gym.make(solo_gym.ENV_ID, controller=name, episode_duration=0.4, command="straight")
        env.reset(seed=0)
        for _ in range(20):
            _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape))
        assert not terminated and info["mpc_failures"] == 0
        speeds[name] = info["base_velocity"][0]
        env.close()
    assert speeds["steady"] != speeds["linear"]  # other weights, other forces


def test_a_registered_variant_reaches_compares_worker_processes(registry, tmp_path):
    registry.register("steady", EXAMPLE)  # known to this process only: the jobs carry it
    outcome = run_compare(
        tmp_path, ["straight"], ["linear", "steady"], seeds=1, workers=2, duration=DURATION, progress=False
    )
    assert (outcome.n_run, outcome.n_errors) == (2, 0)
    records = {r["variant"]: r for r in load_records(tmp_path).values()}
    assert records["steady"]["mpc_variant"] == EXAMPLE and "mpc_variant" not in records["linear"]
    assert records["steady"]["metrics"]["rmse_vx"] != records["linear"]["metrics"]["rmse_vx"]
    assert "steady" in (tmp_path / "report.md").read_text()


def test_a_package_declaring_the_entry_point_runs_through_the_cli_on_two_workers(tmp_path):
    site = plugin_site(tmp_path, "demo-steady = solo_plugin_demo.variants:DemoMPC")
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([site, str(ROOT)])}
    args = ["compare", "--scenario", "straight", "--variants", "linear,demo-steady", "--seeds", "1"]
    args += ["--duration", str(DURATION), "--workers", "2", "--out", str(out)]
    done = subprocess.run(
        [sys.executable, "-m", "solo_gym.cli", *args], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    by_variant = {r["variant"]: r for r in records}
    assert set(by_variant) == {"linear", "demo-steady"}
    assert "error" not in by_variant["demo-steady"]
    assert by_variant["demo-steady"]["metrics"]["duration"] == pytest.approx(DURATION)
    # The variant is listed where the command line names the valid ones.
    listed = subprocess.run(
        [sys.executable, "-m", "solo_gym.cli", "run", "--help"], env=env, capture_output=True, text=True, timeout=120
    )
    assert "demo-steady" in listed.stdout


def test_a_broken_entry_point_is_named_when_asked_for(registry, monkeypatch, tmp_path):
    site = plugin_site(
        tmp_path,
        "no-colon = solo_plugin_demo.variants.DemoMPC\nmissing = solo_plugin_demo.nowhere:DemoMPC\n"
        "no-class = solo_plugin_demo.variants:Absent",
    )
    monkeypatch.syspath_prepend(site)
    monkeypatch.setattr(registry, "_discovered", False)
    names = registry.variant_names()
    assert {"no-colon", "missing", "no-class"} <= set(names)
    with pytest.raises(ValueError, match="entry point 'no-colon'.*is broken.*'package.module:Class'"):
        gym.make(solo_gym.ENV_ID, controller="no-colon")
    with pytest.raises(ImportError, match=r"'missing' cannot be imported .*solo-plugin-demo 0.1.*nowhere"):
        gym.make(solo_gym.ENV_ID, controller="missing")
    assert "variants has no Absent" in check_variant_available("no-class")


def test_bad_registrations_say_what_is_wrong(registry):
    with pytest.raises(ValueError, match="target must be 'package.module:Class', got 'SteadyLinearMPC'"):
        registry.register("steady", "SteadyLinearMPC")
    with pytest.raises(ValueError, match="name must be letters.*got 'linear@fast'"):
        registry.register("linear@fast", EXAMPLE)
    with pytest.raises(ValueError, match="'linear' .* is built in"):
        registry.register("linear", EXAMPLE)
    registry.register("steady", EXAMPLE)
    registry.register("steady", EXAMPLE)  # the same again: nothing happens
    with pytest.raises(ValueError, match="'steady' is already registered to controllers.mpc.examples:SteadyLinear"):
        registry.register("steady", f"{__name__}:ShortLinearMPC")
    with pytest.raises(ValueError, match="unknown MPC variant 'stedy'; valid: linear, nonlinear, footsteps, steady"):
        ControlStack(robot(), "stedy")
    registry.register("undeclared", f"{__name__}:Undeclared")
    with pytest.raises(ValueError, match="no solve delay for variant 'undeclared'.*declare solve_latency"):
        ControlStack(robot(), "undeclared")
    registry.register("no-solve", f"{__name__}:NotAVariant")
    with pytest.raises(
        TypeError, match=r"'no-solve' \(.*NotAVariant.*\): NotAVariant is no MPC variant: it lacks reset"
    ):
        ControlStack(robot(), "no-solve")


def test_the_example_is_the_linear_mpc_with_other_weights():
    config = StackConfig().mpc
    rob = robot()
    from controllers.mpc.base import CentroidalBody

    mpc = SteadyLinearMPC.from_body(config, CentroidalBody(rob.mass, rob.inertia_init))
    assert mpc.config.state_weights == SteadyLinearMPC.STATE_WEIGHTS != config.state_weights
    assert mpc.config.horizon == config.horizon


@pytest.mark.slow
def test_a_registered_variant_reaches_ray_tasks(registry, tmp_path):
    pytest.importorskip("ray")
    registry.register("steady", EXAMPLE)
    outcome = run_compare(
        tmp_path, ["straight"], ["steady"], seeds=1, workers=2, duration=DURATION, backend="ray", progress=False
    )
    assert (outcome.n_run, outcome.n_errors) == (1, 0)
