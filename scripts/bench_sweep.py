"""Benchmark: episodes/s of a small sweep on the local process pool and on a local Ray instance, in one run.

Both backends run the same sweep (a latency x payload grid, one variant, short walks) with the
same number of workers, each into a fresh folder, so neither resumes the other; the wall time
includes starting the workers (and, for Ray, the instance), as a user's run would. The records
of the two runs are compared: the numbers must be the same.

Usage: python scripts/bench_sweep.py [--workers W] [--seeds N] [--duration S] [--variant V]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from solo_gym.compare.store import load_records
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
    args = parser.parse_args()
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
        same = runs["local"] == runs["ray"]
        print(f"  same records on both backends: {'yes' if same else 'NO'}")
        if not same:
            raise SystemExit(1)


if __name__ == "__main__":
    main()
