"""Render the README's picture: Solo-12 trotting under the linear MPC stack, offscreen.

python scripts/render_readme_image.py [--out scripts/images/solo12_trot.png]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import solo_gym  # noqa: F401


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="scripts/images/solo12_trot.png")
    parser.add_argument("--time", type=float, default=3.1, help="seconds into the 'straight' scenario")
    args = parser.parse_args()
    env = gym.make(
        "solo_gym/Solo12-v0", controller="linear", command="straight", render_mode="rgb_array", width=960, height=540
    )
    env.reset(seed=0)
    for _ in range(int(round(args.time / 0.02))):
        env.step(np.zeros(8))
    image = env.render()
    env.close()
    import matplotlib.image

    matplotlib.image.imsave(args.out, image)
    print(f"wrote {args.out} ({image.shape[1]}x{image.shape[0]})")


if __name__ == "__main__":
    main()
