"""``python -m benchmarks.limit``: solve the offline bound of the benchmark's suite into the cache."""

from benchmarks.limit.suite import main

main()
