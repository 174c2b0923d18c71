"""What a local worker process runs before its first unit (standard library only, so that it runs
before the worker's imports of the project: a driver killed meanwhile still takes it along)."""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal

__all__ = ["die_with_driver"]

_PR_SET_PDEATHSIG = 1


def die_with_driver() -> None:
    """The kernel kills this process when the driver that started it dies (Linux's parent death
    signal), so that a killed run leaves no worker computing or waiting; Ctrl-C is the driver's."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the pool's own shutdown is all there is
        pass
    driver = multiprocessing.parent_process()
    if driver is not None and os.getppid() != driver.pid:  # the driver died before the signal was set
        os._exit(1)
