"""Benchmark: episodes/s of a small sweep on the local process pool and on a local Ray instance, in one run.

Both backends run the same sweep (a latency x payload grid, one variant, short walks) with the
same number of workers, each into a fresh folder, so neither resumes the other; the wall time
includes starting the workers (and, for Ray, the instance), as a user's run would. The records
of the two runs are compared: the numbers must be the same.

``--json`` prints the figures as one JSON object on stdout (the lines go to stderr): per backend
the episodes, the wall time and the episodes/s, and each backend's metrics by episode key.

Usage: python scripts/bench_sweep.py [--workers W] [--seeds N] [--duration S] [--variant V] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

from solo_gym.campaign.store import load_records
from solo_gym.sweep import build_grids, run_sweep

PARAMS = ["latency=0.002,0.02", "payload=0,0.5,1"]


def bench(backend: str, out: Path, args: argparse.Namespace) -> tuple[int, float]:
    """Run the sweep on ``backend`` into ``out``; return (episodes run, wall seconds)."""
    start = time.perf_counter()
    outcome = run_sweep(
        out,
        build_grids(PARAMS),
        [args.variant],
        args.seeds,
        duration=args.duration,
        workers=args.workers,
        backend=backend,
        progress=False,
    )
    if outcome.n_errors:
        raise SystemExit(f"{backend}: {outcome.n_errors} episodes failed (see {out}/errors.jsonl)")
    return outcome.n_run, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--duration", type=float, default=2.0, help="seconds per episode")
    parser.add_argument("--variant", default="linear")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object on stdout")
    args = parser.parse_args()
    if not args.json:
        run(args)
        return
    with contextlib.redirect_stdout(sys.stderr):
        figures = run(args)
    print(json.dumps(figures))


def run(args: argparse.Namespace) -> dict:
    """Run the sweep on both backends, print a line each; return the figures (what --json prints).

    Exits with status 1 when the two backends' records differ.
    """
    figures: dict = {"backends": {}}
    cells = sum(g.n_cells for g in build_grids(PARAMS))
    print(
        f"sweep {' x '.join(PARAMS)}: {cells} cells x {args.seeds} seeds x {args.variant}, "
        f"{args.duration:g} s episodes, {args.workers} workers"
    )
    with tempfile.TemporaryDirectory() as tmp:
        runs = {}
        for backend in ("local", "ray"):
            out = Path(tmp) / backend
            n, wall = bench(backend, out, args)
            runs[backend] = {k: r["metrics"] for k, r in load_records(out).items()}
            print(f"  {backend:<5}  {n} episodes in {wall:6.1f} s  ->  {n / wall:.3f} episodes/s")
            figures["backends"][backend] = {
                "episodes": n,
                "wall_s": wall,
                "episodes_per_s": n / wall,
                "metrics": runs[backend],
            }
        same = runs["local"] == runs["ray"]
        print(f"  same records on both backends: {'yes' if same else 'NO'}")
        if not same:
            raise SystemExit(1)
    return figures


if __name__ == "__main__":
    main()
