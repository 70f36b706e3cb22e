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
