"""A short demo rollout: constant currents on an ISO 8608 class C road (``mr-demo``)."""

from __future__ import annotations

import sys

if not __package__:  # run by path: the package's relative imports need the package
    print("run it as `mr-demo` or `python -m mr_suspension_env.demo`", file=sys.stderr)
    raise SystemExit(2)

import argparse
from collections.abc import Sequence
from typing import NoReturn

import gymnasium as gym
import numpy as np

from . import ENV_ID
from .validation import check_count


def run(currents: Sequence[float] = (0.0, 1.5, 3.0), seed: int = 0) -> list[dict[str, float | str]]:
    """Drive one 10 s episode per constant current [A] on the same road; return the metrics."""
    results = []
    for current in currents:
        env = gym.make(ENV_ID)
        env.reset(seed=seed)
        action = np.array([current], dtype=np.float32)
        while True:
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        results.append({"current": float(current), **info["episode_metrics"]})
        env.close()
    return results


class _Parser(argparse.ArgumentParser):
    """Errors as one line and exit 2, as every command of the project."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _seed(text: str) -> int:
    try:
        return check_count("--seed", int(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"a road seed is a whole number >= 0, got {text!r}") from error


def main(argv: Sequence[str] | None = None) -> None:
    parser = _Parser(prog="mr-demo", description=__doc__)
    parser.add_argument("--seed", type=_seed, default=0, help="road seed (default 0)")
    args = parser.parse_args(argv)
    print(f"{ENV_ID}: 10 s on an ISO 8608 class C road at 72 km/h, constant damper currents")
    print(f"{'current [A]':>12} {'a_w [m/s^2]':>12} {'RMS acc':>9} {'DLC':>7} {'RMS defl [mm]':>14}")
    for row in run(seed=args.seed):
        print(f"{row['current']:12.1f} {row['body_acc_wk_rms']:12.3f} {row['body_acc_rms']:9.3f} "
              f"{row['dlc']:7.3f} {1000 * row['deflection_rms']:14.2f}")


if __name__ == "__main__":
    main()
