"""The compiled cores compiled without reference counting (sim.jit) keep the two rules that make
that safe: they allocate nothing and return no array."""

from __future__ import annotations

import ast
import importlib
import pathlib

import numpy as np
import pytest
from numba import types
from numba.core.registry import CPUDispatcher

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: numpy calls that allocate (or, for np.interp on a scalar, allocate inside numba's version)
ALLOCATING = {
    "empty",
    "zeros",
    "ones",
    "full",
    "empty_like",
    "zeros_like",
    "ones_like",
    "full_like",
    "array",
    "asarray",
    "ascontiguousarray",
    "copy",
    "arange",
    "linspace",
    "concatenate",
    "stack",
    "hstack",
    "vstack",
    "interp",
    "where",
    "sort",
    "argsort",
    "searchsorted",
    "dot",
    "cross",
}


def _is_core(dec: ast.expr) -> bool:
    text = ast.unparse(dec)
    return text == "core" or text.startswith("core(")


def _cores() -> list[tuple[str, ast.FunctionDef]]:
    found = []
    for path in sorted((ROOT / "sim").rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and any(_is_core(d) for d in node.decorator_list):
                found.append((str(path.relative_to(ROOT)), node))
    return found


def test_the_cores_are_found():
    names = {node.name for _, node in _cores()}
    # the per-step path of the flight loop
    hot = ("step_parts", "flow_into_row", "controller_step", "estimate_core", "_physics_step", "_run_core")
    assert set(hot) <= names


@pytest.mark.parametrize("path,node", _cores(), ids=lambda v: v.name if isinstance(v, ast.FunctionDef) else v)
def test_core_allocates_nothing(path, node):
    calls = {
        (sub.func.attr if isinstance(sub.func, ast.Attribute) else getattr(sub.func, "id", ""))
        for sub in ast.walk(node)
        if isinstance(sub, ast.Call)
    }
    assert not calls & ALLOCATING, f"{path}:{node.lineno} {node.name} calls {sorted(calls & ALLOCATING)}"


def _has_array(t) -> bool:
    if isinstance(t, types.Array):
        return True
    if isinstance(t, types.BaseTuple):
        return any(_has_array(x) for x in t)
    return False


def test_compiled_cores_return_no_array():
    """Every core compiled in this process (a short flight and a batch compile or load them)
    returns scalars, tuples of scalars or nothing; and the rules are what the decorator sets."""
    from sim.flight import fly, fly_batch
    from sim.pilots import FlightScript, ManualPilot

    script = FlightScript(ManualPilot(3, duration=1.0))
    fly(script, seed=3)
    fly_batch([script, script], seeds=[3, 4], with_sensors=False)
    checked = 0
    modules = {path[:-3].replace("/", ".") for path, _ in _cores()}
    for name in sorted(modules):
        mod = importlib.import_module(name)
        for attr, obj in vars(mod).items():
            if not isinstance(obj, CPUDispatcher) or obj.py_func.__module__ != name:
                continue
            if obj.targetoptions.get("_nrt") is not False:
                continue
            for cres in obj.overloads.values():
                checked += 1
                ret = cres.signature.return_type
                assert not _has_array(ret), f"{name}.{attr} returns {ret}"
    assert checked > 0


def test_interp_core_is_numpy_interp():
    from sim.effects.battery import interp_core

    rng = np.random.default_rng(0)
    xp = np.sort(rng.uniform(0.0, 1.0, 12))
    xp[0], xp[-1] = 0.0, 1.0
    fp = np.cumsum(rng.uniform(0.1, 1.0, 12))
    x = np.concatenate([rng.uniform(-0.2, 1.2, 500), xp, [0.0, 1.0]])
    got = np.array([interp_core(v, xp, fp) for v in x])
    np.testing.assert_array_equal(got, np.interp(x, xp, fp))


def test_an_edit_of_an_imported_file_refreshes_the_disk_cache(tmp_path):
    """A cached function calling into another file picks up an edit of that file (numba's own
    stamp covers only the defining file, so its cache would keep the old callee); a run with
    nothing edited, or with only a file the caller does not import edited, loads from the cache."""
    import os
    import subprocess
    import sys

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(
        "from sim.jit import core\nK = 1.0\n\n@core\ndef f(x):\n    return x + K\n"
    )
    (pkg / "other.py").write_text("from .callee import f\nL = 1.0\n")  # imports the callee, not imported
    (pkg / "caller.py").write_text(
        "from sim.jit import jit\nfrom .callee import f\n\n@jit\ndef g(x):\n    return f(x) * 2.0\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    env.pop("NUMBA_CACHE_DIR", None)
    probe = "import pkg.caller as c; print(c.g(1.0), sum(c.g.stats.cache_hits.values()))"

    def run() -> tuple[float, int]:
        cmd = [sys.executable, "-c", probe]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        value, hits = out.stdout.split()
        return float(value), int(hits)

    assert run() == (4.0, 0)  # compiled and written to pkg/__pycache__
    assert run() == (4.0, 1)  # loaded from the cache
    assert list((pkg / "__pycache__").glob("caller.g-*.nbi"))
    (pkg / "callee.py").write_text((pkg / "callee.py").read_text().replace("K = 1.0", "K = 2.0"))
    assert run() == (6.0, 0)  # the caller's file is unchanged, yet it was compiled again
    assert run() == (6.0, 1)
    (pkg / "other.py").write_text("from .callee import f\nL = 2.0\n")
    assert run() == (6.0, 1)  # nothing the caller imports changed


def test_the_flight_loop_cache_depends_on_the_models_it_calls_not_on_the_sensors():
    from sim.jit import source_files

    sim_dir = ROOT / "sim"

    def deps(name: str) -> set[str]:
        return {str(f.relative_to(sim_dir)) for f in source_files(str(sim_dir / name))}

    loop = deps("loop.py")
    assert {"effects/induced_flow.py", "kernel.py", "control/core.py", "estimates.py", "jit.py"} <= loop
    assert not {"sensors/imu.py", "dataset.py", "flight.py", "env.py"} & loop
    assert "effects/rotor.py" in deps("kernel.py") and "loop.py" not in deps("kernel.py")
    assert "sensors/_math.py" in deps("sensors/imu.py")


def test_the_import_scan_finds_every_form_of_import(tmp_path):
    """Parenthesised names with comments, backslash continuations, submodules imported from a
    package, absolute imports of the same package; not other packages."""
    from sim.jit import source_files

    pkg = tmp_path / "pk"
    (pkg / "sub").mkdir(parents=True)
    for name in ("__init__", "a", "b", "c", "d", "unused", "sub/__init__", "sub/e"):
        (pkg / f"{name}.py").write_text("")
    (pkg / "d.py").write_text("from .sub import e as renamed\n")
    (pkg / "m.py").write_text(
        "import os\nfrom . import (\n    a,  # first\n    b,\n)\n"
        "def f():\n    from .c import x, \\\n        y\n    import pk.d\n"
    )
    found = {str(f.relative_to(pkg)) for f in source_files(str(pkg / "m.py"))}
    assert found == {"__init__.py", "m.py", "a.py", "b.py", "c.py", "d.py", "sub/__init__.py", "sub/e.py"}


def test_the_models_run_as_plain_python_with_numba_disabled():
    """NUMBA_DISABLE_JIT=1 (for stepping through a model in a debugger) leaves plain functions,
    which give the compiled numbers."""
    import os
    import subprocess
    import sys

    probe = (
        "import numpy as np; from sim.effects import induced_flow as f; "
        "print(repr(f.induced_flow_at_points(np.array([[0.0, 0.0, -0.1]]), "
        "np.array([[0.1, 0.1, 0.0], [-0.1, -0.1, 0.0]]), np.array([6.0, 5.0]), np.array([1.0, 0.0, 0.0]), "
        "0.06, 0.4, np.array([0.0, 0.0, -1.0]))[0].tolist()))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
    plain = ast.literal_eval(out.stdout.strip())
    from sim.effects import induced_flow as f

    compiled = f.induced_flow_at_points(
        np.array([[0.0, 0.0, -0.1]]),
        np.array([[0.1, 0.1, 0.0], [-0.1, -0.1, 0.0]]),
        np.array([6.0, 5.0]),
        np.array([1.0, 0.0, 0.0]),
        0.06,
        0.4,
        np.array([0.0, 0.0, -1.0]),
    )[0]
    assert np.max(np.abs(compiled)) > 0.1
    np.testing.assert_allclose(plain, compiled, rtol=1e-12, atol=1e-15)
