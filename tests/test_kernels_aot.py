"""The filter kernels compiled ahead of time (magcal._jit, magcal.calibration._aot_build).

- the compiled kernels (ahead-of-time module when built, else numba's JIT) give what their
  own source gives when the Python interpreter runs it with numpy, on the calls a calibration
  makes: an independent execution of the same arithmetic;
- the ahead-of-time and the JIT calibrations agree (a fresh interpreter on the JIT);
- the module is used only when it matches the sources, and numba is then never imported;
- the ahead-of-time kernels release the GIL, as the JIT kernels (nogil) do.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import types
from pathlib import Path

import numpy as np
import pytest

from magcal import _jit
from magcal.calibration import _ekf_kernel, _refined_kernel, calibrate
from magcal.errors import CalibrationRefused
from magcal.simulate import SimulationConfig, simulate

ROOT = Path(__file__).resolve().parents[1]
needs_aot = pytest.mark.skipif(
    _jit.aot_module() is None,
    reason=f"ahead-of-time kernels not in use: {_jit.aot_reason()} (python -m "
           "magcal.calibration._aot_build builds them)")


@pytest.fixture(scope="module")
def short_recording():
    """20 s at 50 Hz: 1000 samples, enough motion for every method."""
    return simulate(SimulationConfig(duration_s=20.0, rate_hz=50.0), seed=3)[0]


def _as_python(func, memo=None):
    """``func``'s source as plain Python over numpy, the kernels it calls likewise."""
    memo = {} if memo is None else memo
    namespace = memo.get(id(func.__globals__))
    if namespace is None:
        namespace = memo[id(func.__globals__)] = dict(func.__globals__)
        for name, value in list(namespace.items()):
            inner = getattr(value, "py_func", None)
            if inner is not None:
                namespace[name] = _as_python(inner, memo)
    return types.FunctionType(func.__code__, namespace, func.__name__, func.__defaults__)


def _recorded_calls(monkeypatch, module, names, run):
    """The kernels ``module.<name>`` and the arguments (copies) of every call ``run()`` makes
    to each."""
    calls, kernels = {name: [] for name in names}, {name: getattr(module, name) for name in names}

    def recorder(name):
        def recording(*args):
            calls[name].append([a.copy() if isinstance(a, np.ndarray) else a for a in args])
            return kernels[name](*args)
        return recording

    for name in names:
        monkeypatch.setattr(module, name, recorder(name))
    run()
    for name in names:
        monkeypatch.setattr(module, name, kernels[name])
    return kernels, calls


def _assert_same_outputs(compiled, python):
    assert len(compiled) == len(python)
    for got, expected in zip(compiled, python, strict=True):
        np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(expected, dtype=float),
                                   rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("method", ["1", "2"])
def test_ekf_pass_gives_what_its_source_gives(monkeypatch, short_recording, method):
    kernels, calls = _recorded_calls(monkeypatch, _ekf_kernel, ["ekf_pass"],
                                     lambda: calibrate(short_recording, method))
    kernel, calls = kernels["ekf_pass"], calls["ekf_pass"]
    assert len(calls) >= 2 and np.isfinite(calls[-1][9])  # the last pass gates outliers
    python = _as_python(kernel.py_func)
    for args in (calls[0], calls[-1]):
        _assert_same_outputs(kernel(*args), python(*args))


def test_ekf_pass_on_a_lower_rate_field_gives_what_its_source_gives(monkeypatch):
    """Rows without a field sample (NaN) are propagated through, in both executions."""
    recording = simulate(SimulationConfig(duration_s=20.0, rate_hz=200.0, mag_rate_hz=50.0),
                         seed=3)[0]
    kernels, calls = _recorded_calls(monkeypatch, _ekf_kernel, ["ekf_pass"],
                                     lambda: calibrate(recording, "2"))
    kernel, args = kernels["ekf_pass"], calls["ekf_pass"][-1]
    assert np.isnan(args[1]).any()
    compiled = kernel(*args)
    assert compiled[8] == _ekf_kernel.OK
    _assert_same_outputs(compiled, _as_python(kernel.py_func)(*args))


def test_far_start_ekf_pass_with_the_gain_floor(monkeypatch, short_recording):
    def run():
        try:
            calibrate(short_recording, "2", init="nominal")
        except CalibrationRefused:  # the calls made are what counts here
            pass

    kernels, calls = _recorded_calls(monkeypatch, _ekf_kernel, ["ekf_pass"], run)
    floored = [args for args in calls["ekf_pass"] if np.any(args[12] > 0)]
    assert floored
    kernel = kernels["ekf_pass"]
    _assert_same_outputs(kernel(*floored[0]), _as_python(kernel.py_func)(*floored[0]))


def test_refined_kernels_give_what_their_source_gives(monkeypatch, short_recording):
    kernels, calls = _recorded_calls(monkeypatch, _refined_kernel,
                                     ["filter_pass", "batch_normal_equations"],
                                     lambda: calibrate(short_recording, "refined"))
    filter_pass, batch = kernels["filter_pass"], kernels["batch_normal_equations"]
    args = calls["filter_pass"][-1]
    _assert_same_outputs(filter_pass(*args), _as_python(filter_pass.py_func)(*args))
    batch_calls = calls["batch_normal_equations"]
    assert batch_calls[-1][-1].max() > 0  # the covariance's call: with the gyro noise term
    for args in (batch_calls[0], batch_calls[-1]):
        compiled_directions, python_directions = args[9].copy(), args[9].copy()
        compiled = batch(*args[:9], compiled_directions, args[10])
        python = _as_python(batch.py_func)(*args[:9], python_directions, args[10])
        _assert_same_outputs(compiled, python)
        np.testing.assert_allclose(compiled_directions, python_directions, rtol=1e-10)


RESULTS = r"""
import json, sys
from magcal import _jit
from magcal.calibration import calibrate
from magcal.simulate import SimulationConfig, simulate
recording = simulate(SimulationConfig(duration_s=20.0, rate_hz=50.0), seed=3)[0]
out = {"backend": _jit.backend()}
for method in sys.argv[1:]:
    c = calibrate(recording, method)
    out[method] = [c.offset.tolist(), c.soft_iron.tolist(), c.alignment.tolist(),
                   c.uncertainty["sensitivity"], c.uncertainty["offset"]]
print(json.dumps(out))
"""


def _results_in_fresh_interpreter(methods, **env) -> dict:
    done = subprocess.run([sys.executable, "-c", RESULTS, *methods], capture_output=True,
                          text=True, env={**os.environ, **env}, check=True)
    return json.loads(done.stdout)


@needs_aot
@pytest.mark.slow  # the JIT interpreter compiles the kernels when numba's cache is empty
def test_ahead_of_time_and_jit_calibrations_agree():
    """Methods 1 and 2 end to end on both back ends (the refined kernels are checked against
    their own source above: compiling them once more with the JIT would double the test)."""
    aot = _results_in_fresh_interpreter(("1", "2"))
    jit = _results_in_fresh_interpreter(("1", "2"), MAGCAL_KERNELS="jit")
    assert (aot.pop("backend"), jit.pop("backend")) == ("aot", "jit")
    for method in aot:
        for got, expected in zip(aot[method], jit[method], strict=True):
            np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-9, err_msg=method)


@needs_aot
def test_calibrating_with_the_module_never_imports_numba(tmp_path):
    probe = textwrap.dedent("""
        import sys
        import magcal.calibration.kondo
        from magcal.cli import main
        status = main(["simulate", sys.argv[1], "--duration", "20", "--rate", "50"])
        status += main(["calibrate", sys.argv[1], "--method", "2", "-o", sys.argv[2]])
        status += main(["calibrate", sys.argv[1], "--method", "1", "-o", sys.argv[2]])
        print(status, "numba" in sys.modules, "llvmlite" in sys.modules)
    """)
    done = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "r.csv"),
                           str(tmp_path / "p.json")], capture_output=True, text=True, check=True)
    assert done.stdout.split()[-3:] == ["0", "False", "False"], done.stderr
    assert "compiling" not in done.stderr


@needs_aot
def test_ahead_of_time_kernels_release_the_gil(monkeypatch, paper_sim):
    """While a kernel computes in a worker thread, this thread keeps running Python."""
    kernels, calls = _recorded_calls(monkeypatch, _ekf_kernel, ["ekf_pass"],
                                     lambda: calibrate(paper_sim[0], "2"))
    args = calls["ekf_pass"][-1]  # a whole pass over 6000 samples
    assert any(_python_ran_during(kernels["ekf_pass"], args) for _ in range(5))


def _python_ran_during(kernel, args) -> bool:
    """Whether this thread ran a little Python while ``kernel`` ran in another thread. A
    kernel holding the GIL lets this thread on only after it returned: never, then."""
    state = {"entered": False, "finished": False}

    def worker():
        state["entered"] = True
        kernel(*args)
        state["finished"] = True

    thread = threading.Thread(target=worker)
    thread.start()
    while not state["entered"]:
        pass
    for _ in range(2000):
        pass
    overlapped = not state["finished"]
    thread.join()
    return overlapped


# --- which kernels are used -------------------------------------------------------------------
def test_the_module_is_used_only_when_it_matches_the_sources(monkeypatch):
    module = types.SimpleNamespace(__file__="_kernels_aot.so", source_digest=lambda: 1234)
    monkeypatch.setattr(_jit.importlib, "import_module", lambda name: module)
    monkeypatch.delenv(_jit.BACKEND_ENV, raising=False)
    monkeypatch.setattr(_jit, "source_digest", lambda: 1234)
    assert _jit._import_aot()[0] is module
    monkeypatch.setattr(_jit, "source_digest", lambda: 99)  # a kernel edited since the build
    assert _jit._import_aot() == (None, "ahead-of-time kernels built from other sources (stale)")
    monkeypatch.setattr(_jit, "source_digest", lambda: 1234)
    monkeypatch.setenv(_jit.BACKEND_ENV, "jit")
    assert _jit._import_aot()[0] is None


def test_a_missing_module_falls_back_to_the_jit(monkeypatch):
    def missing(name):
        raise ModuleNotFoundError(f"No module named '{name}'")

    monkeypatch.setattr(_jit.importlib, "import_module", missing)
    monkeypatch.delenv(_jit.BACKEND_ENV, raising=False)
    module, reason = _jit._import_aot()
    assert module is None and "no ahead-of-time kernels" in reason


def _kernel(name="twice"):
    def twice(values):
        return 2.0 * values
    twice.__module__ = "magcal.calibration._ekf_kernel"  # a kernel module's function
    twice.__name__ = name
    return twice


def test_kernels_come_from_the_module_or_from_numba(monkeypatch):
    monkeypatch.setattr(_jit, "AOT_KERNELS", {})
    compiled = types.SimpleNamespace(twice=lambda values: values * 2.0 + 0.5)  # tell apart
    monkeypatch.setattr(_jit, "_aot_state", (compiled, "test"))
    from_module = _jit.njit(cache=False, aot="f8[::1](f8[::1])")(_kernel())
    assert isinstance(from_module, _jit.AotKernel)
    assert from_module(np.ones(2)).tolist() == [2.5, 2.5]
    with pytest.raises(TypeError, match="C-contiguous float64 array with 1 dimensions"):
        from_module(np.ones(4)[::2])  # compiled for contiguous memory: refused, not misread
    helper = _jit.njit(cache=False)(_kernel("helper"))  # compiled into the module's kernels
    assert not hasattr(helper, "signatures")  # no numba dispatcher made for it up front
    monkeypatch.setattr(_jit, "_aot_state", (None, "stale"))
    from_numba = _jit.njit(cache=False, aot="f8[::1](f8[::1])")(_kernel())
    assert from_numba(np.ones(2)).tolist() == [2.0, 2.0]
    assert len(from_numba.signatures) == 1  # numba compiled it


def test_argument_types_of_a_signature():
    assert _jit.parse_arg_types(
        "Tuple((f8[::1], i8))(f8[:, ::1], f8[:, :], b1[::1], f8, i8[::1], f8[:, :, ::1])") == [
        ("float64", 2, True), ("float64", 2, False), ("bool", 1, True), None,
        ("int64", 1, True), ("float64", 3, True)]


def test_every_kernel_signature_matches_its_function():
    for qualified, (func, signature) in _jit.AOT_KERNELS.items():
        assert len(_jit.parse_arg_types(signature)) == func.__code__.co_argcount, qualified


def test_an_edited_kernel_source_changes_the_digest(tmp_path):
    for name in _jit.KERNEL_SOURCES:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / "magcal" / name, tmp_path / name)
    assert _jit.source_digest(tmp_path) == _jit.source_digest()
    with open(tmp_path / _jit.KERNEL_SOURCES[0], "a") as source:
        source.write("# edited\n")
    assert _jit.source_digest(tmp_path) != _jit.source_digest()
