"""``python -m benchmarks.speed``: the env's throughput beside Pendulum-v1, as ratios."""

from benchmarks.speed.env import main

main()
