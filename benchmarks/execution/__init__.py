"""Where the benchmark's independent units run, and where their results are kept.

``runner``: one validated ``Execution`` (backend, workers, Ray address and timeout) and the one
dispatcher ``run_units``; ``store``: finished units on disk and the per-folder run lock;
``ray_backend``: connecting to Ray within a bounded time; ``worker``: what a local worker process
runs first. (Nothing is imported here, so that a worker process starts light.)
"""
