"""Firmware export: the C header compiles cleanly and the C law equals the Python one."""
from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from server.cli import main
from sim_core.controllers import fuzzy_surface
from sim_core.controllers.bryson import effective_input_limits
from sim_core.errors import ParameterError
from sim_core.firmware.generator import export_firmware, run_firmware_check
from sim_core.firmware.generator import FLOAT_TOLERANCE, GCC_FLAGS
from sim_core.scenario import Scenario
from sim_core.vehicle import PRESETS
from sim_core.controllers.kernel import run_controller

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


EXPORTED = {
    "lqr": "lqr", "integral_lqr": "integral_lqr", "fuzzy": "fuzzy",
    # the integral outer loop and the attitude-only mode are exported too
    "fuzzy_integral": {"type": "fuzzy", "outer_loop": "integral_lqr", "integral_axes": ["x", "y", "z"]},
    "lqr_attitude_only": {"type": "lqr", "attitude_mode": "attitude"},
}


@pytest.fixture(scope="module", params=list(EXPORTED))
def exported(request, tmp_path_factory):
    return export_firmware(EXPORTED[request.param], tmp_path_factory.mktemp(request.param), points=128, seed=3)


def _scales() -> np.ndarray:
    """U1max, U2max, U3max, U4max the exported OS4 controllers clip to."""
    lim = effective_input_limits(PRESETS["os4"])
    return np.array([lim[1], lim[2], lim[3], lim[4]])


@needs_gcc
def test_exported_c_agrees_with_python_on_at_least_100_points(exported):
    check = run_firmware_check(exported)
    assert check.compiled, check.output
    assert check.returncode == 0, check.output
    n = exported.points
    assert n >= 100 and check.u.shape == (n, 4)
    scale = _scales()
    assert np.max(np.abs(check.u - exported.expected["u"]) / scale) <= 1e-9
    assert np.max(np.abs(check.omega - exported.expected["omega"])) <= 1e-9 * PRESETS["os4"].rotor_speed_max_rad_s
    assert np.allclose(check.memory, exported.expected["memory"], rtol=1e-9, atol=1e-12)
    assert np.array_equal(check.clipped, exported.expected["clipped"])
    # The inputs cover the linear range as well as saturation.
    assert 0.3 * n <= np.sum(exported.expected["clipped"] == 0) <= 0.9 * n


def test_vectors_are_the_python_controller(exported):
    """The expected values come from the same compiled law a simulation runs (the Controller's own call)."""
    from sim_core.compare import resolve_controllers

    _, (settings,) = resolve_controllers([exported.settings])
    assert settings.type == exported.controller
    controller = settings.build(PRESETS["os4"])
    x, ref, mem = exported.inputs["state"], exported.inputs["reference"], exported.inputs["memory"].copy()
    for i in range(0, exported.points, 9):
        m = mem[i:i + 1].copy()
        u = run_controller(controller, 0.0, x[i:i + 1], ref[i], dt=exported.inputs["dt_s"], memory=m)
        assert np.array_equal(u[0], exported.expected["u"][i])
        assert np.array_equal(m[0], exported.expected["memory"][i])


@needs_gcc
def test_single_precision_build_agrees_within_float_tolerance(tmp_path):
    export = export_firmware("fuzzy", tmp_path, points=100, seed=11)
    check = run_firmware_check(export, single_precision=True)
    assert check.compiled, check.output
    assert check.returncode == 0, check.output
    assert check.summary["max_relative_error_u"] <= FLOAT_TOLERANCE
    assert check.summary["max_relative_error_u"] > 0.0          # it really ran in float


@needs_gcc
def test_header_compiles_in_a_unit_that_uses_nothing(exported, tmp_path):
    unit = tmp_path / "other.c"
    unit.write_text('#include "quadsat_controller.h"\nint quadsat_kind(void) { return QS_KIND; }\n')
    build = subprocess.run(["gcc", *GCC_FLAGS, "-pedantic", "-I", str(exported.directory), "-c", str(unit),
                            "-o", str(tmp_path / "other.o")], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr


@needs_gcc
def test_the_c_check_fails_when_python_and_c_disagree(tmp_path):
    export = export_firmware("lqr", tmp_path, points=100)
    text = export.vectors.read_text()
    # Corrupt the first expected U2 of the vectors: the C program must notice.
    start = text.index("QS_TEST_EXPECTED_U")
    row = text.index("{", text.index("{", start) + 1)
    end = text.index("}", row)
    values = text[row + 1:end].split(", ")
    values[1] = repr(float(values[1]) + 1e-3)
    export.vectors.write_text(text[:row + 1] + ", ".join(values) + text[end:])
    check = run_firmware_check(export)
    assert check.compiled
    assert check.returncode == 1
    assert "FAIL" in check.output


def test_header_holds_the_limits_gains_mixer_and_fuzzy_table(tmp_path):
    export = export_firmware("fuzzy", tmp_path, points=100)
    header = export.header.read_text()
    assert "static inline int qs_mix(" in header and "static inline int qs_control(" in header
    assert re.search(r"#define QS_U2_MAX_NM 0\.379", header)   # hover authority 2 l b (Ω²max - Ω²hover)
    size = fuzzy_surface.DEFAULT_GRID_SIZE
    match = re.search(r"static const QS_TABLE_REAL values\[(\d+)\] = \{(.*?)\};", header, re.S)
    assert int(match.group(1)) == size * size
    table = np.array([float(v) for v in match.group(2).replace("\n", " ").split(",")])
    assert np.array_equal(table, fuzzy_surface.fuzzy_surface(size).ravel())
    lqr_header = export_firmware("lqr", tmp_path / "lqr", points=100).header.read_text()
    assert "qs_lqr_gain" in lqr_header and "qs_fuzzy_table" not in lqr_header


def test_export_refuses_unsupported_or_too_few(tmp_path):
    with pytest.raises(ParameterError) as info:
        export_firmware("geometric", tmp_path)
    assert info.value.field == "controller"
    with pytest.raises(ParameterError) as info:
        export_firmware("lqr", tmp_path, points=99)
    assert info.value.field == "points"


@needs_gcc
def test_cli_exports_and_checks(tmp_path, capsys):
    scenario = tmp_path / "s.json"
    scenario.write_text(Scenario.model_validate({"controller": {"type": "integral_lqr", "integral_axes": ["z"]},
                                                 "control_rate_hz": 200, "physics_rate_hz": 1000}).model_dump_json())
    out = tmp_path / "fw"
    assert main(["export-firmware", "--controller", "integral_lqr", "--out", str(out), "--scenario", str(scenario),
                 "--check"]) == 0
    printed = capsys.readouterr().out
    assert "PASS" in printed
    vectors = (out / "quadsat_test_vectors.h").read_text()
    assert "#define QS_TEST_DT_S 0.005" in vectors
    # The scenario's settings were used: only z is integrated.
    assert re.search(r"qs_integral_axes\(void\)\n\{\n    static const qs_real values\[4\] = \{\n\s+0\.0, 0\.0, 1\.0, 0\.0",
                     (out / "quadsat_controller.h").read_text())


def test_cli_bad_input_exits_2(tmp_path, capsys):
    assert main(["export-firmware", "--controller", "fuzzy", "--out", str(tmp_path), "--points", "10"]) == 2
    assert "points" in capsys.readouterr().err
    settings = tmp_path / "bad.json"
    settings.write_text('{"type": "fuzzy", "output_gain": [3, 1, 1]}')
    assert main(["export-firmware", "--controller", "fuzzy", "--out", str(tmp_path), "--settings", str(settings)]) == 2
    assert "output_gain" in capsys.readouterr().err
