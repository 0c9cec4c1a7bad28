"""numba for the filter kernels: one place that says when they compile.

Kernels are cached on disk by numba: compiled once per install (seconds to tens of seconds),
afterwards loaded from the cache (a few hundredths of a second). The compile is announced
once per process, just before numba starts it; a cache load is silent. The library itself
prints nothing: a front end names where the notice goes (the CLI: one line on stderr).

Importing this module does not import numba (``magcal --version`` stays light); the kernel
modules take :func:`njit` from here instead of from numba.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

_notice: Callable[[], None] | None = None
_announced = False
_installed = False
_lock = threading.Lock()


def set_compile_notice(callback: Callable[[], None] | None) -> None:
    """Call ``callback()`` once, before the first kernel compile of this process (None: off)."""
    global _notice
    _notice = callback


def njit(*args, **options):
    """``numba.njit``, with the compile notice installed first."""
    import numba

    _install_listener()
    return numba.njit(*args, **options)


def _install_listener() -> None:
    global _installed
    with _lock:
        if _installed:
            return
        from numba.core import event

        class _FirstCompile(event.Listener):
            def on_start(self, ev):  # numba fires this on a cache miss only
                if ev.data["dispatcher"].py_func.__module__.startswith("magcal."):
                    _announce()

            def on_end(self, ev):
                pass

        event.register("numba:compile", _FirstCompile())
        _installed = True


def _announce() -> None:
    global _announced
    with _lock:
        if _announced or _notice is None:
            return
        _announced = True
    _notice()
