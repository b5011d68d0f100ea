"""What the package layout promises: warpquat stands alone (warp and numpy, no USD), and
importing it changes no global configuration."""

import json
import os
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "warpquat"


def test_importing_warpquat_imports_no_usd_and_changes_no_warp_configuration():
    probe = """
import json, sys
import warp as wp
before = {k: repr(v) for k, v in vars(wp.config).items() if not k.startswith("_")}
import warpquat
after = {k: repr(v) for k, v in vars(wp.config).items() if not k.startswith("_")}
print(json.dumps({"pxr": "pxr" in sys.modules, "usd_io": "usd_io" in sys.modules,
                  "changed": sorted(k for k in before if before[k] != after.get(k))}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"pxr": False, "usd_io": False, "changed": []}


def test_kernel_modules_are_built_where_a_call_first_uses_them_and_help_loads_no_warp():
    """Defining kernels costs start-up time (the Bezier's and the fit's modules about 0.2 s
    together, the two-key families a slerp call does not launch about 0.25 s): importing
    warpquat builds none, a slerp call builds the one interpolate family it launches (a
    Warp module of its own), a one-call Bezier the window's kernels alone (none on the CPU's
    vectorised window), not the tables' module, a Bezier that builds tables its plan's one
    sampling family, and `warpquat --help` imports neither Warp nor USD."""
    probe = """
import json, sys
import numpy as np
import warpquat as wq
from warp._src.context import user_modules  # Warp's registry of the modules kernels were defined in
kernels = lambda: sorted(m.rsplit(".", 1)[1] for m in sys.modules
                         if m.startswith("warpquat._kernels.") and m.rsplit(".", 1)[1] not in ("lookup", "overloads"))
methods = lambda: sorted(m.rsplit(".", 1)[1] for m in user_modules if m.startswith("warpquat._kernels.interpolate."))
at_import = kernels()
keys = np.tile(np.array([0, 0, 0, 1], np.float32), (4, 2, 1))
wq.sample(keys, np.arange(4.0), [0.5, 1.5], device="cpu")
after_slerp, slerp_methods = kernels(), methods()
wq.sample(keys, np.arange(4.0), [0.5, 1.5], method="bezier", device="cpu")
after_bezier = kernels()
wq.sample(keys, np.arange(4.0), [0.5, 1.5], method="held", device="cpu")
print(json.dumps({"import": at_import, "slerp": after_slerp, "slerp methods": slerp_methods, "bezier": after_bezier,
                  "then held": methods()}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {
        "import": [], "slerp": ["interpolate", "prepare"], "slerp methods": ["sample_slerp_poly_near_checked"],
        "bezier": ["bezier_curve", "bezier_window", "interpolate", "prepare"],
        "then held": ["sample_held_checked", "sample_slerp_poly_near_checked"]}
    # a one-call Bezier on the CPU's vectorised window (plan loop "gathered") defines none of
    # the Bezier's kernels (.bezier's tables, about 0.25 s, nor .bezier_window's): its device
    # functions are in .bezier_curve
    probe = """
import json, sys
import numpy as np
import warpquat as wq
rng = np.random.default_rng(0)
keys = np.cumsum(rng.normal(size=(2000, 32, 4)) * 0.01, axis=0) + rng.normal(size=(1, 32, 4))
keys = (keys / np.linalg.norm(keys, axis=-1, keepdims=True)).astype(np.float32)
times = np.arange(0, 1999, 3.0) + 0.37
plan = wq.Sampler(keys, np.arange(2000.0), method="bezier", device="cpu").plan(times.size, single_use=True)
wq.sample(keys, np.arange(2000.0), times, method="bezier", device="cpu")
print(json.dumps({"plan": [plan.loop, plan.handles], "kernels": sorted(
    m.rsplit(".", 1)[1] for m in sys.modules if m.startswith("warpquat._kernels.bezier"))}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"plan": ["gathered", "window"], "kernels": ["bezier_curve"]}
    # a Bezier that builds tables defines the one sampling family its plan takes (a Warp
    # module of its own), not the tables' six families' twelve kernels
    probe = """
import json
import numpy as np
import warpquat as wq
from warp._src.context import user_modules
rng = np.random.default_rng(0)
keys = np.cumsum(rng.normal(size=(40, 3, 4)) * 0.01, axis=0) + rng.normal(size=(1, 3, 4))
keys = (keys / np.linalg.norm(keys, axis=-1, keepdims=True)).astype(np.float32)
sampler = wq.Sampler(keys, np.arange(40.0), method="bezier", device="cpu")
times = np.linspace(0.0, 39.0, 400)
plan = sampler.plan(times.size)
sampler(times)
print(json.dumps({"plan": [plan.handles, plan.inner], "families": sorted(
    m.rsplit(".", 1)[1] for m in user_modules if m.startswith("warpquat._kernels.bezier."))}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    got = json.loads(out.strip().splitlines()[-1])
    assert got["plan"][0] == "tables" and len(got["families"]) == 1, got
    assert got["families"][0].startswith("sample_bezier"), got
    probe = """
import json, sys
from usd_io.cli import main
code = main(["--help"])
print(json.dumps({"code": code, "loaded": sorted(m for m in ("warp", "pxr", "warpquat") if m in sys.modules)}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"code": 0, "loaded": []}
    # `python -m warpquat` imports the package before its __main__: that import loads nothing
    probe = """
import json, runpy, sys
sys.argv = ["warpquat", "--help"]
try:
    runpy.run_module("warpquat", run_name="__main__")
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "loaded": sorted(m for m in ("warp", "pxr", "numpy") if m in sys.modules)}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"code": 0, "loaded": []}


def test_the_console_script_freezes_what_it_made_before_the_interpreter_exits():
    """The installed command's entry (pyproject's console script, which `python -m warpquat`
    finds too) runs main() and returns its exit code, then freezes the objects made out of
    the garbage collector, so that the interpreter's exit does not walk Warp's tables."""
    import tomllib

    with open(Path(__file__).resolve().parents[1] / "pyproject.toml", "rb") as f:
        assert tomllib.load(f)["project"]["scripts"]["warpquat"] == "usd_io.cli:run"
    probe = """
import gc, json, sys
from usd_io.cli import run
sys.argv = ["warpquat", "info", "no_such_file.usda"]
before = gc.get_freeze_count()
code = run()
print(json.dumps({"code": code, "frozen_before": before, "frozen_after": gc.get_freeze_count() > 0}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"code": 1, "frozen_before": 0, "frozen_after": True}


def test_info_and_version_load_no_warp():
    """`warpquat info` reads USD alone, and `--version` reads the package's version: neither
    pays for Warp's import and initialisation (0.7 s of a 1 s command)."""
    probe = """
import contextlib, io, json, sys
from usd_io.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(["info", "examples/cmu_walk_120fps.usda"])
print(json.dumps({"code": code, "warp": "warp" in sys.modules}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parent.parent).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"code": 0, "warp": False}
    version = subprocess.run([sys.executable, "-X", "importtime", "-m", "warpquat", "--version"], capture_output=True,
                             text=True, check=True)
    assert version.stdout.startswith("warpquat ") and " warp\n" not in version.stderr + "\n"


def test_every_public_name_resolves_to_what_its_module_defines():
    """warpquat's names are imported on first use: each of __all__ is found, is the object
    its module defines (a module where the name is one), and is the same object again."""
    import importlib

    import warpquat

    assert set(warpquat.__all__) - {"__version__"} == set(warpquat._DEFINED_IN)
    for name, module in warpquat._DEFINED_IN.items():
        value = getattr(warpquat, name)
        expected = importlib.import_module(f"warpquat.{module or name}")
        assert value is (getattr(expected, name) if module else expected), name
        assert getattr(warpquat, name) is value
    assert set(warpquat.__all__) <= set(dir(warpquat))


def test_the_kernel_library_never_names_usd_io_or_pxr_and_no_module_is_long():
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        assert "usd_io" not in text and "pxr" not in text, path
    for path in sorted(PACKAGE.rglob("*.py")) + sorted((PACKAGE.parent / "usd_io").rglob("*.py")):
        lines = path.read_text().count("\n")
        assert lines <= 720, f"{path}: {lines} lines"


def test_cpu_outputs_are_numpy_memory_of_the_asked_shape_and_type():
    """On the CPU the library's new arrays are NumPy allocations wrapped without a copy (so
    that Linux backs large ones with huge pages): each of the shape and element type asked
    for, its own memory, and the NumPy view a caller gets shares it."""
    import numpy as np
    import warp as wp

    from warpquat._host import new_array

    for dtype, tail, scalar in ((wp.quatf, (4,), np.float32), (wp.mat33d, (3, 3), np.float64),
                                (wp.vec3f, (3,), np.float32), (wp.int32, (), np.int32)):
        a, b = new_array((5, 3), dtype, "cpu"), new_array((5, 3), dtype, "cpu")
        assert a.shape == (5, 3) and a.dtype is dtype
        view = a.numpy()
        assert view.shape == (5, 3) + tail and view.dtype == scalar
        assert isinstance(a._ref, np.ndarray) and np.shares_memory(view, a._ref)
        assert not np.shares_memory(view, b.numpy())
    assert new_array(7, wp.float64, "cpu").shape == (7,)


def test_a_first_call_split_over_threads_defines_its_kernels_once():
    """The two-key methods' kernels are defined on first use, which may come from two pool
    threads at once (each part of a split launch fetches its kernel): a fresh process's
    first slerp, split over two threads, gives the bits a later one-thread call gives."""
    probe = """
import json
import os
import numpy as np
import warpquat as wq
from warpquat._kernels import interpolate
rng = np.random.default_rng(5)
keys = rng.normal(size=(64, 200, 4)).astype(np.float32)
first = wq.sample(keys, np.arange(64.0), np.linspace(0.0, 63.0, 3001), threads=2, slerp_form="polynomial")
again = wq.sample(keys, np.arange(64.0), np.linspace(0.0, 63.0, 3001), threads=1, slerp_form="polynomial")
print(json.dumps({"same": bool(np.array_equal(first, again)), "defined": sorted(interpolate._DEFINED)}))
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"same": True, "defined": ["sample_slerp_poly_near"]}


def test_a_first_call_split_over_threads_compiles_its_module_once(tmp_path):
    """Warp's module load takes no lock: with an empty kernel cache, the first launches of a
    module on two threads at once each compiled it, in parallel (a first 200-joint call took
    6.6 s against 4.4 s here). A split loads its kernel's module first, on one thread."""
    probe = """
import numpy as np
import warp as wp
wp.config.quiet = False  # Warp names each module it loads, and whether it compiled it
import warpquat as wq
keys = np.random.default_rng(5).normal(size=(3000, 200, 4)).astype(np.float32)
wq.sample(keys, np.arange(3000.0), np.arange(0.0, 2999.0, 2.4), threads=2, device="cpu")
"""
    env = dict(os.environ, WARP_CACHE_PATH=str(tmp_path / "kernel_cache"))
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=600)
    compiled = [line.split()[1] for line in (run.stdout + run.stderr).splitlines() if line.endswith("(compiled)")]
    assert run.returncode == 0, run.stderr
    assert any(m.startswith("warpquat._kernels.interpolate.sample_slerp") for m in compiled), compiled
    assert len(compiled) == len(set(compiled)), compiled


def test_a_forked_child_runs_parallel_parts_on_workers_of_its_own():
    """A child forked after a parallel call inherits none of its parent's worker threads: its
    own parallel calls start new ones instead of waiting on parts nobody takes."""
    probe = """
import os, sys, time
from warpquat._host import _in_parallel
ran = []
_in_parallel([lambda: ran.append(0), lambda: ran.append(1)])  # the parent's workers start
pid = os.fork()
if pid == 0:
    done = []
    _in_parallel([lambda: done.append(0), lambda: done.append(1)])  # as many parts as the parent's
    os._exit(0 if sorted(done) == [0, 1] else 3)
deadline = time.monotonic() + 20
while time.monotonic() < deadline:
    finished, status = os.waitpid(pid, os.WNOHANG)
    if finished:
        print("child", os.waitstatus_to_exitcode(status))
        break
    time.sleep(0.05)
else:
    os.kill(pid, 9)
    print("child hung")
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60).stdout
    assert out.strip().splitlines()[-1] == "child 0"
