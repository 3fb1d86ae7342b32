"""solo_gym.mujoco_log: MuJoCo's warnings reach logging, and no MUJOCO_LOG.TXT lands in the current directory.

Each case runs in a fresh interpreter (the warning handler is process-wide) whose current
directory is an empty temporary one, and makes the real Solo-12 simulation go unstable.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
UNSTABLE = "Nan, Inf or huge value in QVEL"  # MuJoCo's warning for a NaN joint velocity

# Make the Solo-12 physics unstable (NaN velocities); report how often MuJoCo counted the warning.
PROVOKE = textwrap.dedent(
    """
    import mujoco, numpy as np
    from solo_gym.model import Physics
    physics = Physics.from_config()
    physics.data.qvel[:] = np.nan
    mujoco.mj_step(physics.model, physics.data)
    print("counted", physics.data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number)
    """
)


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_warnings_are_logged_and_no_log_file_is_written(tmp_path):
    code = "import logging\nlogging.basicConfig(format='%(levelname)s %(name)s %(message)s')\n"
    code += "from solo_gym.mujoco_log import route_mujoco_warnings\nassert route_mujoco_warnings()\n" + PROVOKE
    result = _run(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert "counted 1" in result.stdout  # MuJoCo did warn
    assert f"WARNING solo_gym.mujoco_log MuJoCo warning: {UNSTABLE}" in result.stderr
    assert UNSTABLE not in result.stdout  # not printed by MuJoCo's default handler
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT


def test_the_cli_routes_warnings_to_its_log(tmp_path):
    code = textwrap.dedent(
        """
        from solo_gym.cli import main
        try:
            main(["view", "missing.rrd"])
        except SystemExit:
            pass
        """
    )
    result = _run(code + PROVOKE, tmp_path)
    assert result.returncode == 0, result.stderr
    assert "counted 1" in result.stdout
    assert f"WARNING MuJoCo warning: {UNSTABLE}" in result.stderr  # the CLI's log format
    assert list(tmp_path.iterdir()) == []


def test_a_users_own_handler_is_kept(tmp_path):
    code = textwrap.dedent(
        """
        import mujoco
        seen = []
        mujoco.set_mju_user_warning(seen.append)
        from solo_gym.mujoco_log import route_mujoco_warnings
        assert route_mujoco_warnings() is False
        """
    )
    code += PROVOKE + "print('seen', len(seen))\n"
    result = _run(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert "seen 1" in result.stdout
    assert list(tmp_path.iterdir()) == []


def test_library_users_get_the_routing_without_the_cli(tmp_path):
    # gym.make and compare's worker processes never run the CLI: importing the model routes them.
    code = "import logging\nlogging.basicConfig(format='%(levelname)s %(name)s %(message)s')\n" + PROVOKE
    result = _run(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert "counted 1" in result.stdout
    assert f"WARNING solo_gym.mujoco_log MuJoCo warning: {UNSTABLE}" in result.stderr
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT
