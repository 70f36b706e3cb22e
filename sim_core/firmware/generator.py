"""Export a built controller as a C99 header for a flight controller, with a test program.

:func:`export_firmware` builds the controller exactly as a simulation would (same settings, same
nominal vehicle, same parameter vector) and writes into a folder:

- ``quadsat_controller.h``: gains, limits, the fuzzy lookup table (a ``const`` array), the
  control law ``qs_control`` and the mixer ``qs_mix``, all ``static inline`` (C99, no allocation,
  no globals; compiles with ``gcc -std=c99 -Wall -Wextra -Werror``);
- ``quadsat_test_vectors.h``: ``points`` random inputs (state, reference, controller memory) and
  the Python controller's outputs for them (commands, clipped flag, memory after the call, rotor
  speeds from the mixer);
- ``test_controller.c``: runs the C law on every input, prints its outputs and exits 1 if any
  deviates from Python by more than the tolerance (relative to the limits);
- ``Makefile``: ``make test``.

:func:`run_firmware_check` compiles and runs the test program and parses what it printed, so a
caller (the test suite, ``quadsat export-firmware --check``) can compare against Python itself.
"""
from __future__ import annotations

import dataclasses
import math
import shutil
import string
import subprocess
import tempfile
from collections.abc import Sequence
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from sim_core import quaternion
from sim_core.controllers import registry
from sim_core.controllers.base import DEFAULT_CONTEXT, Controller, DesignContext
from sim_core.controllers.kernel import control_law
from sim_core.errors import ParameterError
from sim_core.firmware import templates
from sim_core.controllers.firmware_adapter import FirmwareAdapter, c_literal
from sim_core.mixer import speeds_from_inputs
from sim_core.vehicle import GRAVITY_M_S2, PRESETS, VehicleParameters

SUPPORTED_CONTROLLERS = registry.with_capability("firmware_export")
HEADER_NAME = "quadsat_controller.h"
VECTORS_NAME = "quadsat_test_vectors.h"
PROGRAM_NAME = "test_controller.c"
DEFAULT_POINTS = 128
DEFAULT_TOLERANCE = 1e-9          # double build, relative to the limits
FLOAT_TOLERANCE = 1e-4            # single-precision build (QS_REAL=float)
GCC_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


@dataclasses.dataclass(frozen=True)
class FirmwareExport:
    """What :func:`export_firmware` wrote.

    Attributes
    ----------
    directory : Path
    controller : str
        Controller type.
    header, vectors, program, makefile : Path
    points : int
        Test inputs in the vectors file.
    tolerance : float
        Largest deviation the test program accepts (relative to the limits).
    inputs : dict of ndarray
        ``state (P, 13)``, ``reference (P, 15)``, ``memory (P, M)``, ``dt_s`` (float).
    expected : dict of ndarray
        Python's ``u (P, 4)``, ``clipped (P,)``, ``memory (P, M)``, ``omega (P, 4)``.
    settings : dict
        The controller settings exported (JSON-ready).
    """

    directory: Path
    controller: str
    header: Path
    vectors: Path
    program: Path
    makefile: Path
    points: int
    tolerance: float
    inputs: dict[str, Any]
    expected: dict[str, Any]
    settings: dict[str, Any] = dataclasses.field(default_factory=dict)


def _version() -> str:
    try:
        return version("quadsat")
    except Exception:  # noqa: BLE001 - not installed: a source checkout
        return "dev"


_c = c_literal


def build_export_controller(controller: str | dict[str, Any] | BaseModel, vehicle: VehicleParameters,
                            context: DesignContext = DEFAULT_CONTEXT) -> tuple[BaseModel, Controller]:
    """Validated settings and the built controller to export.

    Parameters
    ----------
    controller : str, dict or settings model
        What :func:`sim_core.controllers.registry.resolve` accepts.
    vehicle : VehicleParameters
        The nominal vehicle of the design.
    context : DesignContext
        The flight the design is for (default: a hover at heading 0).

    Returns
    -------
    settings : BaseModel
    controller : Controller

    Raises
    ------
    ParameterError
        Unsupported type or bad settings (naming ``controller`` or its field).
    """
    settings = registry.resolve(controller)
    if settings.type not in SUPPORTED_CONTROLLERS:
        raise ParameterError("controller", f"firmware export supports {list(SUPPORTED_CONTROLLERS)}, not {settings.type!r}")
    controller = settings.build(vehicle, context)
    return settings, controller


def adapter_of(c: Controller) -> FirmwareAdapter:
    """The firmware adapter of a built controller (its registry entry's).

    Parameters
    ----------
    c : Controller

    Returns
    -------
    FirmwareAdapter

    Raises
    ------
    ParameterError
        A controller that cannot be exported.
    """
    adapter = registry.entry(c.name).firmware
    if adapter is None:
        raise ParameterError("controller", f"firmware export supports {list(SUPPORTED_CONTROLLERS)}, not {c.name!r}")
    return adapter


def _run_law(dt: float):
    def run(c: Controller, full: np.ndarray, reference: np.ndarray, memory: np.ndarray) -> int:
        return control_law(c.kind, 0.0, full, np.ascontiguousarray(reference), c.nominal.to_vector(), c.parameters,
                           memory, dt, np.zeros(4))
    return run


def _test_inputs(c: Controller, points: int, rng: np.random.Generator, dt: float) -> dict[str, Any]:
    n = points
    # Most points near hover (the linear range of every law), one in five far off (saturation).
    far = rng.random(n) < 0.2
    scale = np.where(far, 5.0, 1.0)
    ref = np.zeros((n, 15))
    ref[:, 0:3] = rng.uniform(-1, 1, (n, 3)) + np.array([0.0, 0.0, 1.0])
    ref[:, 3:6] = rng.uniform(-0.3, 0.3, (n, 3)) * scale[:, None]
    ref[:, 6:9] = rng.uniform(-0.5, 0.5, (n, 3)) * scale[:, None]
    ref[:, 9] = rng.uniform(-math.pi, math.pi, n)
    ref[:, 10] = rng.uniform(-0.3, 0.3, n)
    tilted = rng.random(n) < 0.2
    ref[:, 11:15] = quaternion.from_euler_zyx(ref[:, 9], np.where(tilted, rng.normal(0, 0.05, n), 0.0),
                                              np.where(tilted, rng.normal(0, 0.05, n), 0.0))
    x = np.zeros((n, 13))
    x[:, 0:3] = ref[:, 0:3] + rng.normal(0, 0.1, (n, 3)) * scale[:, None]
    x[:, 3:6] = rng.normal(0, 0.2, (n, 3)) * scale[:, None]
    x[:, 6:10] = quaternion.from_euler_zyx(ref[:, 9] + rng.normal(0, 0.1, n) * scale, rng.normal(0, 0.06, n) * scale,
                                           rng.normal(0, 0.06, n) * scale)
    x[:, 10:13] = rng.normal(0, 0.3, (n, 3)) * scale[:, None]
    memory = adapter_of(c).test_memory(c, x, ref, scale, rng, _run_law(dt))
    return {"state": x, "reference": ref, "memory": memory, "dt_s": dt}


def _expected(c: Controller, inputs: dict[str, Any]) -> dict[str, Any]:
    x, ref, memory_in, dt = inputs["state"], inputs["reference"], inputs["memory"], inputs["dt_s"]
    n = len(x)
    nominal = c.nominal.to_vector()
    u = np.zeros((n, 4))
    omega = np.zeros((n, 4))
    clipped = np.zeros(n, dtype=int)
    memory = memory_in.copy()
    full = np.zeros(17)
    v = c.nominal
    for i in range(n):
        full[:13] = x[i]
        clipped[i] = control_law(c.kind, 0.0, full, np.ascontiguousarray(ref[i]), nominal, c.parameters, memory[i], dt, u[i])
        speeds_from_inputs(u[i], v.thrust_coefficient, v.drag_coefficient, v.arm_length_m, v.rotor_speed_min_rad_s,
                           v.rotor_speed_max_rad_s, omega[i])
    return {"u": u, "clipped": clipped, "memory": memory, "omega": omega}


def _matrix(name: str, rows: np.ndarray, ctype: str = "double") -> str:
    rows = np.atleast_2d(rows)
    width = rows.shape[1]
    lines = ",\n".join("    {" + ", ".join(_c(v) for v in row) + "}" for row in rows)
    return f"static const {ctype} {name}[QS_TEST_POINTS][{width}] = {{\n{lines}\n}};\n"


def _vectors_source(c: Controller, inputs: dict[str, Any], expected: dict[str, Any]) -> str:
    n = len(inputs["state"])
    m = max(1, c.memory_size)

    def padded(a: np.ndarray) -> np.ndarray:
        out = np.zeros((n, m))
        out[:, :a.shape[1]] = a
        return out

    parts = [
        f"/* {VECTORS_NAME}: {n} inputs and the Python controller's outputs (generated by quadsat {_version()}). */",
        "#ifndef QUADSAT_TEST_VECTORS_H",
        "#define QUADSAT_TEST_VECTORS_H",
        f"#define QS_TEST_POINTS {n}",
        f"#define QS_TEST_DT_S {_c(inputs['dt_s'])}",
        _matrix("QS_TEST_STATE", inputs["state"]),
        _matrix("QS_TEST_REFERENCE", inputs["reference"]),
        _matrix("QS_TEST_MEMORY_IN", padded(inputs["memory"])),
        _matrix("QS_TEST_EXPECTED_U", expected["u"]),
        _matrix("QS_TEST_EXPECTED_OMEGA", expected["omega"]),
        _matrix("QS_TEST_EXPECTED_MEMORY", padded(expected["memory"])),
        "static const int QS_TEST_EXPECTED_CLIPPED[QS_TEST_POINTS] = {"
        + ", ".join(str(int(k)) for k in expected["clipped"]) + "};",
        "#endif",
        "",
    ]
    return "\n".join(parts)


def export_firmware(controller: str | dict[str, Any] | BaseModel, out_dir: str | Path, *,
                    vehicle: VehicleParameters | None = None, scenario=None, points: int = DEFAULT_POINTS,
                    seed: int = 0, tolerance: float = DEFAULT_TOLERANCE) -> FirmwareExport:
    """Write the C header, test vectors, test program and Makefile of one controller.

    Parameters
    ----------
    controller : str, dict or settings model
        ``"lqr"``, ``"integral_lqr"``, ``"fuzzy"`` or their settings.
    out_dir : path
        Folder to write into (created).
    vehicle : VehicleParameters, optional
        Nominal vehicle; default: the scenario's, else the OS4 preset.
    scenario : Scenario, optional
        Gives the vehicle, the control period and the reference heading the LQR is designed about.
    points : int
        Number of test inputs (at least 100).
    seed : int
        Seed of the test inputs.
    tolerance : float
        Largest deviation the test program accepts, relative to the command limits.

    Returns
    -------
    FirmwareExport

    Raises
    ------
    ParameterError
        Unsupported controller, bad settings or too few points.
    """
    if points < 100:
        raise ParameterError("points", f"at least 100 test points, got {points}")
    if vehicle is None:
        vehicle = scenario.nominal_vehicle if scenario is not None else PRESETS["os4"]
    dt = 1.0 / scenario.control_rate_hz if scenario is not None else 0.01
    settings, c = build_export_controller(controller, vehicle,
                                          scenario.design_context if scenario is not None else DEFAULT_CONTEXT)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    limits = c.info["input_limits"]
    adapter = adapter_of(c)
    constants, laws, title = adapter.constants(c), adapter.laws, adapter.title
    inertia = vehicle.inertia
    header = string.Template(templates.HEADER).substitute(
        filename=HEADER_NAME, title=title, version=_version(), controller=settings.type, kind=c.kind,
        vehicle=f"{vehicle.name} (m = {vehicle.mass_kg:g} kg)", memory_size=c.memory_size, gravity=_c(GRAVITY_M_S2),
        mass=_c(vehicle.mass_kg), ixx=_c(inertia[0, 0]), iyy=_c(inertia[1, 1]), izz=_c(inertia[2, 2]),
        b=_c(vehicle.thrust_coefficient), d=_c(vehicle.drag_coefficient), arm=_c(vehicle.arm_length_m),
        speed_min=_c(vehicle.rotor_speed_min_rad_s), speed_max=_c(vehicle.rotor_speed_max_rad_s),
        u1_min=_c(limits["U1_min"]), u1_max=_c(limits["U1_max"]), u2_max=_c(limits["U2_max"]),
        u3_max=_c(limits["U3_max"]), u4_max=_c(limits["U4_max"]), constants=constants, laws=laws)
    if not np.allclose(np.asarray(inertia) - np.diag(np.diag(inertia)), 0.0):
        raise ParameterError("vehicle.inertia_kgm2", "firmware export needs a diagonal inertia (principal axes)")
    rng = np.random.default_rng(seed)
    inputs = _test_inputs(c, points, rng, dt)
    expected = _expected(c, inputs)
    program = string.Template(templates.TEST_PROGRAM).substitute(
        filename=PROGRAM_NAME, header=HEADER_NAME, vectors=VECTORS_NAME, points=points, version=_version(),
        tolerance=f"{tolerance:.3g}")
    makefile = string.Template(templates.MAKEFILE).substitute(version=_version(), header=HEADER_NAME, vectors=VECTORS_NAME)
    paths = {name: out / name for name in (HEADER_NAME, VECTORS_NAME, PROGRAM_NAME, "Makefile")}
    paths[HEADER_NAME].write_text(header)
    paths[VECTORS_NAME].write_text(_vectors_source(c, inputs, expected))
    paths[PROGRAM_NAME].write_text(program)
    paths["Makefile"].write_text(makefile)
    return FirmwareExport(directory=out, controller=settings.type, header=paths[HEADER_NAME], vectors=paths[VECTORS_NAME],
                          program=paths[PROGRAM_NAME], makefile=paths["Makefile"], points=points, tolerance=tolerance,
                          inputs=inputs, expected=expected, settings=settings.model_dump(mode="json"))


@dataclasses.dataclass(frozen=True)
class FirmwareCheck:
    """Outcome of compiling and running the test program.

    Attributes
    ----------
    returncode : int
        The test program's exit status (0: within tolerance), or the compiler's if it failed.
    compiled : bool
    output : str
        Compiler diagnostics, or what the program printed.
    u, omega, memory : ndarray
        The C outputs per point (empty if it did not run).
    clipped : ndarray of int
    summary : dict
        ``max_relative_error_u``, ``..._omega``, ``..._memory``, ``clipped_flag_mismatches``.
    """

    returncode: int
    compiled: bool
    output: str
    u: np.ndarray
    omega: np.ndarray
    memory: np.ndarray
    clipped: np.ndarray
    summary: dict[str, float]


def run_firmware_check(export: FirmwareExport, compiler: str = "gcc", single_precision: bool = False,
                       extra_flags: Sequence[str] = (), timeout_s: float = 120.0) -> FirmwareCheck:
    """Compile the test program with ``-std=c99 -Wall -Wextra -Werror`` and run it.

    Parameters
    ----------
    export : FirmwareExport
    compiler : str
        C compiler (found on PATH).
    single_precision : bool
        Build with ``QS_REAL=float`` and ``QS_TABLE_REAL=float`` (tolerance :data:`FLOAT_TOLERANCE`).
    extra_flags : sequence of str
        More compiler flags.
    timeout_s : float
        Longest the compiler and the program may each take (s).

    Returns
    -------
    FirmwareCheck

    Raises
    ------
    FileNotFoundError
        If the compiler is not installed.
    """
    cc = shutil.which(compiler)
    if cc is None:
        raise FileNotFoundError(f"C compiler {compiler!r} not found on PATH")
    flags = list(GCC_FLAGS) + list(extra_flags)
    if single_precision:
        flags += ["-DQS_REAL=float", "-DQS_TABLE_REAL=float", f"-DQS_TOLERANCE={FLOAT_TOLERANCE!r}"]
    empty = np.zeros((0, 4))
    with tempfile.TemporaryDirectory(prefix="quadsat-fw-") as tmp:
        binary = Path(tmp) / "test_controller"
        build = subprocess.run([cc, *flags, "-I", str(export.directory), "-o", str(binary), str(export.program), "-lm"],
                               capture_output=True, text=True, timeout=timeout_s)
        if build.returncode != 0:
            return FirmwareCheck(build.returncode, False, build.stderr + build.stdout, empty, empty, empty,
                                 np.zeros(0, dtype=int), {})
        run = subprocess.run([str(binary)], capture_output=True, text=True, timeout=timeout_s, cwd=tmp)
    m = export.inputs["memory"].shape[1]
    u, omega, memory, clipped, summary = [], [], [], [], {}
    for line in run.stdout.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "point":
            values = [float(v) for v in parts[3:]]
            clipped.append(int(parts[2]))
            u.append(values[0:4])
            omega.append(values[4:8])
            memory.append(values[8:8 + m])
        elif len(parts) == 2 and parts[0].startswith(("max_relative_error", "clipped_flag")):
            summary[parts[0]] = float(parts[1])
    return FirmwareCheck(run.returncode, True, run.stdout + run.stderr, np.array(u).reshape(-1, 4),
                         np.array(omega).reshape(-1, 4), np.array(memory, dtype=float).reshape(len(u), m),
                         np.array(clipped, dtype=int), summary)
