"""The estimator kernel accessor: compiled by numba when it can be, interpreted otherwise.

:func:`get_kernel` returns the entry points of :mod:`clid_ros.core.kernels` (``run_block``,
``run_one``) compiled by ``numba.njit(cache=True)`` when numba imports and compiles here,
otherwise the interpreted functions themselves (with one ``RuntimeWarning`` saying why). Both
run the same source and give the same numbers. Set ``CLID_ROS_PURE=1`` to force the interpreted
kernel (used by the tests and the speed benchmark).

This is the only module that imports numba, and only when the compiled kernel is first
requested: importing the rest of ``clid_ros.core`` does not load it.

How the compiled kernel is built (measured on the estimator benchmark, see
benchmarks/estimator_speed.py):

* the functions in ``kernels.JITABLE`` are registered with ``register_jitable`` *without
  reference counting* (``_nrt=False``; none of them allocates): with it, every call of a stage
  increfs and decrefs each array it touches, atomically, and the loop ran at a third of the
  speed of one monolithic function; without it, the stages cost nothing;
* the entry points take a one-field numba structref holding the ``KernelState`` (``bind``), so
  a call from Python unboxes one object instead of the ~50 fields of the state: the per-sample
  ``update()`` is dominated by that call.

numba's on-disk cache of ``run_block``/``run_one`` is keyed on kernels.py (its source file): a
change of the compile options here needs a touch of kernels.py, or the cache keeps the old code.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from . import kernels


@dataclass(frozen=True)
class Kernel:
    """Entry points of one backend: ``run_block(h, y, r, u, ua, theta_out, yhat_out, eps0_out,
    record) -> consumed``, ``run_one(h, y, r, u, ua) -> ŷ``, where ``h = bind(state)``."""

    run_block: Callable[..., int]
    run_one: Callable[..., float]
    bind: Callable[[kernels.KernelState], Any]
    backend: str  # "numba" or "python"


PURE = Kernel(kernels.run_block, kernels.run_one, kernels.StateBox, "python")

# numba's structref type and proxy mirroring kernels.StateBox, created by _compile(); module
# globals so that the types in numba's on-disk cache index pickle by reference
StateBoxType: Any = None
StateBoxRef: Any = None


def _box(state: kernels.KernelState) -> Any:  # compiled by _compile() (cached)
    return StateBoxRef(state)


_compiled: Kernel | None = None
_failure: str | None = None


def _define_structref() -> None:
    global StateBoxType, StateBoxRef
    from numba.core import types
    from numba.experimental import structref

    class _Type(types.StructRef):
        def preprocess_fields(self, fields: Any) -> Any:
            return tuple((name, types.unliteral(typ)) for name, typ in fields)

    class _Ref(structref.StructRefProxy):
        __slots__ = ()

    for cls, name in ((_Type, "StateBoxType"), (_Ref, "StateBoxRef")):
        cls.__name__ = cls.__qualname__ = name
        cls.__module__ = __name__
    structref.register(_Type)
    structref.define_proxy(_Ref, _Type, ["state"])
    StateBoxType, StateBoxRef = _Type, _Ref


def _compile() -> Kernel | None:
    global _failure
    try:
        import numba
        from numba.extending import register_jitable
    except Exception as exc:  # ImportError, or a broken llvmlite install
        _failure = f"numba is not importable ({exc})"
        return None
    try:
        if StateBoxType is None:
            _define_structref()
            for fn in kernels.JITABLE:  # register_jitable returns fn unchanged
                register_jitable(_nrt=False)(fn)
        bind = numba.njit(cache=True)(_box)
        run_block = numba.njit(cache=True, nogil=True)(kernels.run_block)
        run_one = numba.njit(cache=True, nogil=True)(kernels.run_one)
        return Kernel(run_block, run_one, bind, "numba")
    except Exception as exc:  # numba typing/compilation failure
        _failure = f"numba could not compile the estimator kernel ({type(exc).__name__}: {exc})"
        return None


def pure_requested() -> bool:
    return os.environ.get("CLID_ROS_PURE", "") not in ("", "0")


def get_kernel(*, pure: bool | None = None) -> Kernel:
    """The estimator kernel: compiled if possible (and not ``pure``), else interpreted."""
    global _compiled
    if pure if pure is not None else pure_requested():
        return PURE
    if _compiled is None and _failure is None:
        _compiled = _compile()
        if _compiled is None:
            warnings.warn(
                f"clid_ros: {_failure}; falling back to the pure-Python estimator kernel "
                "(same results, ~100x slower)",
                RuntimeWarning,
                stacklevel=2,
            )
    return _compiled if _compiled is not None else PURE


def get_run_block(*, pure: bool | None = None) -> Callable[..., int]:
    """``get_kernel(pure=pure).run_block`` (the batch entry point)."""
    return get_kernel(pure=pure).run_block


def backend_name() -> str:
    """``"numba"`` or ``"python"``: which kernel :func:`get_kernel` gives by default."""
    return get_kernel().backend
