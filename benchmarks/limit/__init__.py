"""The offline optimal bound in the benchmark: ``units`` (one cached solve per realisation and
objective), ``rows`` (the limit rows of a run, replayed through the env) and ``suite`` (the
command that solves the whole suite into the cache: ``python -m benchmarks.limit``)."""
