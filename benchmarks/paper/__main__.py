"""``python -m benchmarks.paper``: the paper's figures and claims, reproduced."""

from benchmarks.paper.figures import main

main()
