"""``python -m benchmarks.compare``: the ``mr-compare-policies`` command."""

from benchmarks.compare.cli import main

main()
