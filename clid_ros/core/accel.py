"""Compiled estimator kernel (numba) with a pure-Python fallback.

``get_run_block()`` returns ``kernels.run_block`` compiled by ``numba.njit`` when numba imports and
compiles here, otherwise the interpreted function itself (with one ``RuntimeWarning`` saying why).
Both run the same source, so their results agree to rounding (tested to 1e-12). Set
``CLID_ROS_PURE=1`` to force the interpreted kernel (used by the tests and the speed benchmark).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable

from . import kernels

_compiled: Callable[..., None] | None = None
_failure: str | None = None


def _compile() -> Callable[..., None] | None:
    global _failure
    try:
        import numba
    except Exception as exc:  # ImportError, or a broken llvmlite install
        _failure = f"numba is not importable ({exc})"
        return None
    try:
        fn: Callable[..., None] = numba.njit(cache=True, nogil=True)(kernels.run_block)
        return fn
    except Exception as exc:  # numba typing/compilation failure
        _failure = f"numba could not compile the estimator kernel ({type(exc).__name__}: {exc})"
        return None


def pure_requested() -> bool:
    return os.environ.get("CLID_ROS_PURE", "") not in ("", "0")


def get_run_block(*, pure: bool | None = None) -> Callable[..., None]:
    """The estimator sample loop: compiled if possible (and not ``pure``), else interpreted."""
    global _compiled
    if pure if pure is not None else pure_requested():
        return kernels.run_block
    if _compiled is None and _failure is None:
        _compiled = _compile()
        if _compiled is None:
            warnings.warn(
                f"clid_ros: {_failure}; falling back to the pure-Python estimator kernel "
                "(same results, ~100x slower)",
                RuntimeWarning,
                stacklevel=2,
            )
    return _compiled if _compiled is not None else kernels.run_block


def backend_name() -> str:
    """``"numba"`` or ``"python"``: which kernel :func:`get_run_block` gives by default."""
    fn = get_run_block()
    return "python" if fn is kernels.run_block else "numba"
