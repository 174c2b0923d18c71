"""``python -m benchmarks.train.ars``: the ``mr-train-ars`` command."""

from benchmarks.train.ars.cli import main

raise SystemExit(main())
