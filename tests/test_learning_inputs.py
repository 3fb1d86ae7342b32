"""What ``solo-gym imitate`` and ``train`` do with bad options, torn files, many workers and Ctrl-C."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.imitation import Dataset, _episodes, collect  # noqa: E402
from solo_gym.cli import main  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def test_a_torn_cache_part_is_named_and_collected_again(tmp_path, caplog, capsys):
    episodes = _episodes(0, 1, 1)
    prefix = str(tmp_path / "validation")
    first = collect(episodes, "footsteps", cache=prefix, progress="validation")
    bar = capsys.readouterr().err
    assert "validation" in bar and "1/1" in bar  # the progress bar counts episodes
    part = Path(f"{prefix}_part0000.npz")
    assert part.is_file() and not list(tmp_path.glob("*.tmp*"))  # written whole, no leftovers
    part.write_bytes(part.read_bytes()[:100])  # a crash mid-write on a filesystem without atomic rename
    with pytest.raises(ValueError, match="validation_part0000.npz"):
        Dataset.load(str(part))
    with caplog.at_level(logging.WARNING):
        again = collect(episodes, "footsteps", cache=prefix)
    assert "validation_part0000.npz" in caplog.text and "collecting it again" in caplog.text
    np.testing.assert_array_equal(again.obs, first.obs)  # the same episode, the same states
    np.testing.assert_array_equal(again.labels, first.labels)
    assert len(Dataset.load(str(part))) == len(first)  # and the part is whole again


def test_imitate_checks_init_before_collecting_and_warns_about_workers_above_the_cores(tmp_path, caplog, capsys):
    out = tmp_path / "run"
    args = ["imitate", "--episodes", "2", "--dagger", "1", "--workers", "1000", "--out", str(out)]
    with caplog.at_level(logging.WARNING):
        code = main([*args, "--init", str(tmp_path / "missing")])
    err = capsys.readouterr().err
    assert code == 2 and "--init" in err and "missing" in err and "Traceback" not in err
    assert "--workers 1000 is more than this machine's" in caplog.text
    assert not (out / "data_validation.npz").exists() and not list(out.glob("parts/*"))


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--target-kl", "-1"], "expected a finite number > 0, got '-1'"),
        (["--learning-rate", "nan"], "expected a finite number > 0, got 'nan'"),
        (["--n-steps", "1", "--batch-size", "2"], "PPO needs at least 2 steps per rollout"),
        (["--n-steps", "8", "--batch-size", "1"], "--batch-size must be >= 2"),
    ],
)
def test_train_refuses_options_ppo_cannot_run(tmp_path, capsys, options, message):
    argv = ["train", "--controller", "linear", "--timesteps", "32", "--out", str(tmp_path / "t"), *options]
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own refusal
        code = exit_.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "t" / "policy.zip").exists()


@pytest.mark.slow
def test_train_interrupted_by_sigint_saves_its_outputs_and_exits_130(tmp_path):
    out = tmp_path / "t"
    cmd = [sys.executable, "-m", "solo_gym.cli", "train", "--controller", "linear", "--timesteps", "100000"]
    cmd += ["--n-steps", "64", "--eval-every", "0", "--out", str(out)]
    proc = subprocess.Popen(
        cmd, cwd=REPO, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )
    seen = threading.Event()
    stderr: list[str] = []

    def read() -> None:
        for chunk in iter(lambda: proc.stderr.read(1), ""):
            stderr.append(chunk)
            if "PPO:" in "".join(stderr[-200:]):
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert seen.wait(180), "training did not start: " + "".join(stderr)
        time.sleep(2.0)  # inside model.learn
        proc.send_signal(signal.SIGINT)
        code = proc.wait(120)
    finally:
        proc.kill()
    reader.join(5)
    assert code == 130, "".join(stderr)[-2000:]
    summary = json.loads((out / "train.json").read_text())
    assert summary["interrupted"] and 0 < summary["timesteps_done"] < 100_000
    assert (out / "policy.zip").is_file()


def test_train_rounds_timesteps_up_to_whole_rollouts_and_says_so(tmp_path, caplog, capsys):
    out = tmp_path / "t"
    argv = ["train", "--controller", "linear", "--timesteps", "40", "--n-steps", "32", "--eval-every", "0"]
    with caplog.at_level(logging.WARNING):
        assert main([*argv, "--out", str(out)]) == 0
    assert "--timesteps 40 is not a whole number of rollouts of 32 steps" in caplog.text
    assert "training runs 64 steps" in caplog.text
    assert json.loads((out / "train.json").read_text())["timesteps_done"] == 64
    bar = capsys.readouterr().err
    assert "64/64" in bar and "/40" not in bar  # the bar's total is what runs, and it ends there
