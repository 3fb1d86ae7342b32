"""Run the ``solo-gym`` command line in the test's process and capture what it printed."""

from __future__ import annotations

from solo_gym.cli import main


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """Return (exit code, stdout, stderr) of ``solo-gym ARGV`` (argparse's own exits included)."""
    try:
        code = main(list(argv))
    except SystemExit as exit_:  # argparse errors
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err
