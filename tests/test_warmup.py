"""``quadsat warm-up``: compiles (or loads) the simulation loop and says so, with its time."""
from __future__ import annotations

import re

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


def test_editing_any_core_module_selects_a_fresh_compiled_cache(tmp_path):
    """numba's cache checks only the timestamp of the file defining a function, so the cache
    folder is keyed on every sim_core source: editing a control law compiled through
    ``allocation_free`` (its file never names numba), the layout whose offsets are frozen into the
    kernels, or a kernel must each select a new folder, and an untouched tree the same one."""
    import shutil
    from pathlib import Path

    import sim_core
    from sim_core import numba_cache_dir

    package = tmp_path / "sim_core"
    shutil.copytree(Path(sim_core.__file__).parent, package, ignore=shutil.ignore_patterns("__pycache__"))
    assert numba_cache_dir(package) == numba_cache_dir(Path(sim_core.__file__).parent)
    seen = {numba_cache_dir(package)}
    assert b"numba" not in (package / "controllers/cascaded_pd.py").read_bytes()  # the case that went stale
    for module in ("controllers/cascaded_pd.py", "layout.py", "integrate_vectorised.py", "metrics.py"):
        path = package / module
        path.write_bytes(path.read_bytes() + b"\n# edited\n")
        folder = numba_cache_dir(package)
        assert folder not in seen, f"editing {module} kept the compiled cache folder"
        seen.add(folder)
