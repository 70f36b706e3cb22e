"""The `quadsat simulate` command through a real subprocess."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sim_core.simulate import SERIES_COLUMNS

ROOT = Path(__file__).resolve().parents[1]


def quadsat(*args, stdin=None):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True,
                          input=stdin, cwd=ROOT, timeout=300)


def test_simulate_example_prints_metrics_and_writes_series(tmp_path):
    series = tmp_path / "s.csv"
    out = tmp_path / "r.json"
    proc = quadsat("simulate", str(ROOT / "examples" / "hover_pd.json"), "--series", str(series), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    m = doc["metrics"]
    for key in ("rms_error_m", "max_rotor_speed_rad_s", "energy_j", "saturation_fraction", "diverged", "diverged_at_s"):
        assert key in m
    assert set(m["rms_error_m"]) == {"x", "y", "z"}
    assert m["diverged"] is False and m["diverged_at_s"] is None
    assert json.loads(out.read_text()) == doc
    with series.open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0][: len(SERIES_COLUMNS)]) == SERIES_COLUMNS
    assert len(rows) == 1 + 10001
    last = dict(zip(rows[0], map(float, rows[-1])))
    assert last["t"] == pytest.approx(10.0)
    # PD without integral action on a 10 % heavy plant settles low by Δm g / (m kp_z) = 0.1 · 9.81 / 4.
    assert last["z"] - last["z_ref"] == pytest.approx(-0.1 * 9.81 / 4.0, abs=1e-3)


@pytest.mark.parametrize(
    "text, needle",
    [
        ('{"vehicle": {"preset": "os4", "mass_kg": -1}}', "vehicle.mass_kg"),
        ('{"duration_s": "long"}', "duration_s"),
        ('{"vehicle": {"preset": "os4", "inertia_kgm2": [1, 1, -1]}}', "inertia_kgm2"),
        ('{"controller": {"type": "open_loop", "rotor_speeds_rad_s": [1, 2]}}', "controller"),
        ('{"vehicle": ', "not valid JSON"),
        ('{"disturbances": {"force_n": [0, NaN, 0]}}', "disturbances.force_n[1]"),
        ('{"controller": {"type": "pd", "tilt_max_deg": 100}}', "controller.tilt_max_deg"),  # no union tag in the path
    ],
)
def test_bad_input_exits_2_naming_the_field(text, needle):
    proc = quadsat("simulate", "-", stdin=text)
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr


def test_missing_file_exits_2(tmp_path):
    proc = quadsat("simulate", str(tmp_path / "nope.json"))
    assert proc.returncode == 2 and "cannot read" in proc.stderr


def test_cyclic_gc_paused_restores_the_collector():
    import gc

    from server.commands.common import cyclic_gc_paused

    assert gc.isenabled()
    with cyclic_gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with cyclic_gc_paused():
            pass
        assert not gc.isenabled()  # a collector paused before stays paused
    finally:
        gc.enable()


def test_single_threaded_blas_loads_openblas_with_one_thread_unless_told():
    code = ("import os\nfrom server.commands.common import single_threaded_blas\n"
            "with single_threaded_blas():\n    import numpy\n"
            "from threadpoolctl import threadpool_info\n"
            "print(os.environ.get('OPENBLAS_NUM_THREADS'), [p['num_threads'] for p in threadpool_info()"
            " if p['internal_api'] == 'openblas'])\n")

    def run(**extra):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"} | extra
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env,
                              timeout=120)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout.split(" ", 1)

    assert run() == ["None", "[1]\n"]  # one thread, and the variable is gone again
    assert run(OPENBLAS_NUM_THREADS="3")[0] == "3"  # the user's setting is left alone
