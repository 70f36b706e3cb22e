"""``quadsat warm-up``: compiles (or loads) the simulation loop and says so, with its time."""
from __future__ import annotations

import re

from server.cli import main
from sim_core.warmup import warm_up


def test_warm_up_command_announces_the_compilation_and_its_time(capsys):
    assert main(["warm-up"]) == 0
    err = capsys.readouterr().err
    assert "compiling the simulator once" in err
    assert re.search(r"simulator (compiled|already compiled, loaded from the cache) in \d+\.\d s", err), err


def test_a_second_warm_up_compiles_nothing():
    warm_up()
    report = warm_up()
    assert report.compiled is False
    assert report.wall_s > 0
    assert report.cache_dir
