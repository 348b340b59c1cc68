"""One BLAS thread for the small dense solves of the batch fits (:mod:`clid_ros.core.pem`).

The prediction-error fits solve many small problems (per Levenberg–Marquardt step one Householder
QR of the ``N × (n_θ + 1)`` matrix ``[J ε]`` and an SVD or eigendecomposition of an ``n_θ × n_θ``
matrix, :class:`clid_ros.core.pem.DampedSteps`; ``N`` ≈ 10³, ``n_θ`` ≤ 10) between ``lfilter``
calls. OpenBLAS hands each of them to its worker threads; when the other cores are busy (the node
suite, another fit) a woken worker waits for a time slice, and a fit of a few milliseconds
takes tens to hundreds (``benchmarks/blas_threads.py``: ARMAX on SIMUBF 17–21× slower on this
2-core machine under load). One thread does these sizes as fast as two on an idle machine, so
:func:`one_thread` limits every BLAS library the process has loaded (numpy's and scipy's
OpenBLAS, MKL, BLIS …) to one thread while a fit runs, through ``threadpoolctl``, and restores
the previous limits after.

BLAS's thread setting is process-wide, and a limit must be lifted by the thread that set it
(threadpoolctl ≥ 3.8 lets one thread at a time control OpenBLAS): blocks in several Python
threads therefore run one at a time (a lock; nested blocks in one thread enter freely), each
setting and lifting its own limit. Other numpy work running meanwhile in another thread is
single-threaded too. The results do not depend on the limit: for these sizes OpenBLAS computes
every element in the same order with one thread or two (``benchmarks/blas_threads.py`` checks
that the fits are bit-identical).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from typing import Any

_lock = threading.RLock()


@cache
def _controller() -> Any:
    """The BLAS libraries loaded when the first fit runs (numpy's and scipy's: ``pem`` imports
    both), found once (a few ms); ``limit`` on it then costs about 10 µs."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextmanager
def one_thread() -> Iterator[None]:
    """Run the block with every loaded BLAS library limited to one thread, the previous limits
    restored after (blocks in other threads wait; nested blocks in this thread do not)."""
    with _lock, _controller().limit(limits=1, user_api="blas"):
        yield
