"""The filter kernels' compiler: ahead-of-time compiled when that build matches, else numba.

Every kernel is written once, as numba-compilable Python, and decorated with :func:`njit`.
A kernel called from Python names its argument and result types (``aot="RET(ARGS)"``, numba's
signature syntax); those are compiled ahead of time, at install, into one extension module
(:mod:`magcal.calibration._aot_build` builds it, with the helpers they call compiled in). At
run time :func:`njit` hands out that module's function when the module imports and was built
from the kernel sources as they are now (a digest of their files, stored in the module);
``import numba`` then never happens. Otherwise (no compiler at install, a kernel edited since,
``MAGCAL_KERNELS=jit``) it is numba's JIT.

JIT kernels are cached on disk by numba: compiled once per install (seconds to tens of seconds),
afterwards loaded from the cache (a few hundredths of a second). The compile is announced
once per process, just before numba starts it; a cache load is silent. The library itself
prints nothing: a front end names where the notice goes (the CLI: one line on stderr).

Importing this module does not import numba (``magcal --version`` stays light); the kernel
modules take :func:`njit` from here instead of from numba.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import re
import threading
from collections.abc import Callable
from pathlib import Path

#: The extension module built ahead of time, and the kernel sources it is built from (their
#: digest is compiled into it; any edit of these files makes it stale).
AOT_MODULE = "magcal.calibration._kernels_aot"
KERNEL_SOURCES = ("calibration/_ekf_kernel.py", "calibration/_refined_kernel.py")
#: ``jit``: ignore the ahead-of-time module (the build itself, and comparisons, need numba's).
BACKEND_ENV = "MAGCAL_KERNELS"
_KERNEL_MODULES = {"magcal." + name[:-3].replace("/", ".") for name in KERNEL_SOURCES}

_notice: Callable[[], None] | None = None
_announced = False
_installed = False
_lock = threading.Lock()
_aot_state: tuple[object | None, str] | None = None  # (module or None, why)
#: Kernels with an ``aot`` signature, as decorated in this process: qualified name ->
#: (function, signature). What :mod:`magcal.calibration._aot_build` exports.
AOT_KERNELS: dict[str, tuple[Callable, str]] = {}


def set_compile_notice(callback: Callable[[], None] | None) -> None:
    """Call ``callback()`` once, before the first kernel compile of this process (None: off)."""
    global _notice
    _notice = callback


def njit(*args, aot: str | None = None, **options):
    """``numba.njit``, with the compile notice installed first; or, for a kernel with an
    ``aot`` signature, its ahead-of-time compiled function when that build is current."""
    def decorate(func):
        if aot is not None:
            AOT_KERNELS[f"{func.__module__}.{func.__name__}"] = (func, aot)
        module = aot_module()
        if module is not None and func.__module__ in _KERNEL_MODULES:
            if aot is not None:
                return AotKernel(func, getattr(module, func.__name__), aot)
            return _LazyJit(func, options)  # compiled into the module; numba only if called
        return _numba_njit(func, options)
    if args and callable(args[0]):
        return decorate(args[0])
    return decorate


def backend() -> str:
    """``"aot"`` when the kernels come from the ahead-of-time module, else ``"jit"``."""
    return "aot" if aot_module() is not None else "jit"


def aot_module():
    """The ahead-of-time module when it imports and matches the sources, else None."""
    return _load_aot()[0]


def aot_reason() -> str:
    """Why the ahead-of-time module is (not) used, in a few words."""
    return _load_aot()[1]


def source_digest(root: Path | None = None) -> int:
    """Digest of the kernel sources (under ``root``, default this package), as the signed
    64-bit integer compiled into the module."""
    sha = hashlib.sha256()
    root = Path(__file__).resolve().parent if root is None else Path(root)
    for name in KERNEL_SOURCES:
        sha.update(name.encode() + b"\0" + (root / name).read_bytes())
    return int.from_bytes(sha.digest()[:8], "little", signed=True)


def _load_aot() -> tuple[object | None, str]:
    global _aot_state
    if _aot_state is None:
        # The module's package first, outside the lock: importing it decorates the kernels,
        # which ask for this state again (under the lock, that import would wait for itself).
        importlib.import_module(AOT_MODULE.rpartition(".")[0])
    with _lock:
        if _aot_state is None:
            _aot_state = _import_aot()
        return _aot_state


def _import_aot() -> tuple[object | None, str]:
    if os.environ.get(BACKEND_ENV, "").lower() == "jit":
        return None, f"{BACKEND_ENV}=jit"
    try:
        module = importlib.import_module(AOT_MODULE)
    except ImportError as exc:  # not built (no compiler at install), or for another numpy
        return None, f"no ahead-of-time kernels ({exc})"
    try:
        current = source_digest()
    except OSError as exc:  # sources not shipped: nothing to compare the build with
        return None, f"kernel sources unreadable ({exc})"
    if module.source_digest() != current:
        return None, "ahead-of-time kernels built from other sources (stale)"
    return module, f"ahead-of-time kernels ({Path(module.__file__).name})"


class AotKernel:
    """An ahead-of-time compiled kernel: checks that the arrays are what it was compiled for
    (it reads C-contiguous memory as such; numba's JIT would compile another variant)."""

    def __init__(self, py_func, compiled, signature: str):
        self.py_func, self.compiled, self.signature = py_func, compiled, signature
        self.arg_types = parse_arg_types(signature)
        self.__name__, self.__doc__ = py_func.__name__, py_func.__doc__
        self.__wrapped__ = py_func

    def __call__(self, *args):
        if len(args) != len(self.arg_types):
            raise TypeError(f"{self.__name__} takes {len(self.arg_types)} arguments, "
                            f"got {len(args)}")
        for i, (value, expected) in enumerate(zip(args, self.arg_types, strict=True)):
            if expected is not None and not _is_array_of(value, *expected):
                dtype, ndim, contiguous = expected
                raise TypeError(f"{self.__name__}: argument {i + 1} must be a "
                                f"{'C-contiguous ' * contiguous}{dtype} array with {ndim} "
                                "dimensions")
        return self.compiled(*args)

    def __repr__(self):
        return f"<ahead-of-time kernel {self.py_func.__module__}.{self.__name__}>"


class _LazyJit:
    """A helper compiled into the ahead-of-time module: jit-compiled only if Python calls it."""

    def __init__(self, py_func, options):
        self.py_func, self._options, self._compiled = py_func, options, None
        self.__name__, self.__doc__ = py_func.__name__, py_func.__doc__

    def __call__(self, *args):
        if self._compiled is None:
            self._compiled = _numba_njit(self.py_func, self._options)
        return self._compiled(*args)


_DTYPES = {"f8": "float64", "float64": "float64", "i8": "int64", "int64": "int64",
           "b1": "bool", "boolean": "bool"}
_ARRAY = re.compile(r"^(\w+)\[([^\]]*)\]$")


def parse_arg_types(signature: str) -> list[tuple[str, int, bool] | None]:
    """``(dtype, ndim, C-contiguous)`` of each array argument of a numba signature (None: a
    scalar)."""
    depth, start = 0, None
    for i, char in enumerate(signature):  # the arguments: the last top-level parentheses
        if char in "([":
            if depth == 0 and char == "(":
                start = i
            depth += 1
        elif char in ")]":
            depth -= 1
    args = _split_top_level(signature[start + 1:signature.rindex(")")])
    types = []
    for arg in args:
        match = _ARRAY.match(arg.replace(" ", ""))
        if match is None:
            types.append(None)
            continue
        dims = match.group(2)
        types.append((_DTYPES[match.group(1)], dims.count(":") - dims.count("::"),
                      dims.endswith("::1")))
    return types


def _split_top_level(text: str) -> list[str]:
    parts, depth, current = [], 0, ""
    for char in text:
        depth += char in "([" or -(char in ")]")
        if char == "," and depth == 0:
            parts.append(current.strip())
            current = ""
        else:
            current += char
    return parts + ([current.strip()] if current.strip() else [])


def _is_array_of(value, dtype: str, ndim: int, contiguous: bool) -> bool:
    flags = getattr(value, "flags", None)
    return (flags is not None and value.ndim == ndim and value.dtype.name == dtype
            and (flags.c_contiguous or not contiguous))


def _numba_njit(func, options):
    import numba

    _install_listener()
    return numba.njit(**options)(func)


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
