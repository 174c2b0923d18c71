"""``python -m benchmarks.train.sb3``: the ``mr-train-agent`` command."""

from benchmarks.train.sb3.cli import main

raise SystemExit(main())
