"""``quadsat warm-up``: compiles (or loads) the simulation loop and says so, with its time."""
from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

from server.cli import main
from sim_core.warmup import is_cached, warm_up


def test_warm_up_command_says_what_it_does_and_how_long_it_took(capsys):
    assert main(["warm-up"]) == 0
    err = capsys.readouterr().err
    assert "compiling the simulator once" in err or "loading the compiled simulator" in err
    assert re.search(r"simulator (compiled|already compiled, loaded from the cache) in \d+\.\d s", err), err


def test_after_a_warm_up_the_loop_is_cached_and_a_second_one_compiles_nothing():
    warm_up()
    assert is_cached()
    report = warm_up()
    assert report.compiled is False
    assert report.wall_s > 0
    assert report.cache_dir


def _compiled_functions():
    """``{(module file relative to sim_core, name): py_func}`` of every compiled function of the loop."""
    import numba

    import sim_core.controllers.kernel  # noqa: F401
    import sim_core.integrate  # noqa: F401
    import sim_core.integrate_vectorised  # noqa: F401

    root = Path(sim_core.__file__).parent
    found = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("sim_core") or module is None:
            continue
        for value in vars(module).values():
            if isinstance(value, numba.core.dispatcher.Dispatcher) and value.py_func.__module__ == name:
                path = Path(value.py_func.__code__.co_filename).relative_to(root).as_posix()
                found[(path, value.py_func.__name__)] = value.py_func
    return found


def test_editing_a_module_selects_fresh_compiled_code_for_what_depends_on_it_and_only_that(tmp_path):
    """numba's cache checks only the file defining a function, so each function's folder is keyed on
    the sources it is made of (:mod:`sim_core.compile_cache`). Editing a control law compiled through
    ``allocation_free`` (its file never names numba), the layout whose offsets are frozen into the
    kernels, a kernel, or the vehicle module (plain numpy, whose constants the kernels freeze) must each
    give every function that reads them a new key; an edit to one law must leave the other laws and the
    RK4 lane kernel as they are (that is what keeps the edit-compile loop short), and an untouched copy
    must key everything as the package does."""
    from sim_core.compile_cache import PACKAGE_DIR, _start_names, cache_key

    package = tmp_path / "sim_core"
    shutil.copytree(PACKAGE_DIR, package, ignore=shutil.ignore_patterns("__pycache__"))
    functions = _compiled_functions()
    assert len(functions) > 40 and ("controllers/cascaded_pd.py", "law") in functions

    def keys():
        return {k: cache_key(package / k[0], _start_names(f), package) for k, f in functions.items()}

    real = {k: cache_key(PACKAGE_DIR / k[0], _start_names(f)) for k, f in functions.items()}
    before = keys()
    assert before == real
    law, dispatch = ("controllers/cascaded_pd.py", "law"), ("controllers/kernel.py", "control_law_into")
    loop, lanes = ("integrate_vectorised.py", "_advance_block"), ("integrate_vectorised.py", "_rk4_lanes")
    other_laws = [("controllers/fuzzy.py", "law"), ("controllers/lqr.py", "law"), ("controllers/geometric.py", "law")]
    assert b"numba" not in (package / "controllers/cascaded_pd.py").read_bytes()  # the case that once went stale
    must_change = {"controllers/cascaded_pd.py": [law, dispatch, loop, ("integrate_vectorised.py", "run_block"),
                                                  ("integrate_vectorised.py", "run_blocks"), ("integrate.py", "run_batch")],
                   "layout.py": [law, lanes, *other_laws],
                   "integrate_vectorised.py": [loop, lanes],
                   "vehicle.py": [law, lanes, *other_laws]}
    must_stay = {"controllers/cascaded_pd.py": [lanes, *other_laws, ("controllers/common.py", "position_loop")],
                 "integrate_vectorised.py": [law, dispatch, *other_laws],
                 "metrics.py": list(functions)}  # no kernel reads the metrics module
    for module in ("controllers/cascaded_pd.py", "layout.py", "integrate_vectorised.py", "vehicle.py", "metrics.py"):
        path = package / module
        path.write_bytes(path.read_bytes() + b"\n# edited\n")
        after = keys()
        stale = [k for k in must_change.get(module, ()) if after[k] == before[k]]
        assert not stale, f"editing {module} kept the compiled code of {stale}"
        kept = [k for k in must_stay.get(module, ()) if after[k] != before[k]]
        assert not kept, f"editing {module} recompiles {kept}, which cannot depend on it"
        before = after


_STALE_PROBE = """
import json, sys
import numpy as np
from sim_core.controllers.common import height_force, OUTER_LOOP_SIZE
f = np.zeros(3)
ref = np.zeros(15); ref[11] = 1.0
height_force(np.zeros(17), ref, 1.0, np.zeros(OUTER_LOOP_SIZE), 0.0, False, False, f)
stats = height_force.stats
print(json.dumps({"tree": __import__("sim_core").__file__, "f_z": f[2],
                  "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""


def test_an_edited_constant_in_another_module_reaches_an_already_cached_function(tmp_path):
    """End to end with the compiler: ``common.height_force`` freezes ``vehicle.GRAVITY_M_S2`` into its
    machine code. After it is cached, editing the constant in vehicle.py (a file numba's own check never
    looks at for this function) must give the new value; editing an unrelated law must load it from the cache."""
    import json
    import os
    import subprocess

    from sim_core.compile_cache import PACKAGE_DIR

    shutil.copytree(PACKAGE_DIR, tmp_path / "sim_core", ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_CACHE_LOCATOR_CLASSES")}
    env.update(PYTHONPATH=str(tmp_path), XDG_CACHE_HOME=str(tmp_path / "cache"))

    def probe():
        done = subprocess.run([sys.executable, "-c", _STALE_PROBE], env=env, cwd=tmp_path, capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        out = json.loads(done.stdout.strip().splitlines()[-1])
        assert out["tree"].startswith(str(tmp_path))
        return out

    first = probe()
    assert first["f_z"] == 9.81 and first["misses"] == 1
    assert probe()["hits"] == 1  # cached
    vehicle = tmp_path / "sim_core" / "vehicle.py"
    text = vehicle.read_text()
    assert "GRAVITY_M_S2 = 9.81" in text
    vehicle.write_text(text.replace("GRAVITY_M_S2 = 9.81", "GRAVITY_M_S2 = 1.5"))
    edited = probe()
    assert edited["f_z"] == 1.5 and edited["misses"] == 1
    law = tmp_path / "sim_core" / "controllers" / "cascaded_pd.py"
    law.write_text(law.read_text() + "\n# edited\n")
    unrelated = probe()
    assert unrelated["f_z"] == 1.5 and unrelated["hits"] == 1 and unrelated["misses"] == 0
