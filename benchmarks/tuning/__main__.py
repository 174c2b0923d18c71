"""``python -m benchmarks.tuning``: tune the controllers' gains on the tuning roads."""

from benchmarks.tuning.cli import main

main()
