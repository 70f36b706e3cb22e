"""quadsat against RotorPy on the same circle, in one run. Installs nothing; prints figures only.

    python bench/bench_vs_rotorpy.py [--duration 10] [--repeat 3]

When ``rotorpy`` is importable, flies RotorPy's SE(3) controller (``SE3Control``) with its
``Multirotor`` Crazyflie on its ``ThreeDCircularTraj`` (radius 1 m in the horizontal plane,
0.2 Hz, centred at the origin) at RotorPy's usual 100 Hz, and quadsat's geometric controller with
the Crazyflie preset on the same circle (``circle``: radius 1 m, period 5 s, same centre and
start point) at 1 kHz physics / 100 Hz control, and prints both wall times, their ratio, the cost
of one physics step of each and its ratio, and each one's RMS tracking error (so that both are
seen to fly the circle). Without ``rotorpy`` it says so and exits with status 0.

Each side runs once before it is timed (quadsat: loading the compiled loop; RotorPy: imports).
"""
from __future__ import annotations

import argparse
import importlib.util
import sys

import numpy as np
from bench_sim import best_of  # noqa: E402  (bench/ is the script's folder on sys.path)

RADIUS_M = 1.0
FREQUENCY_HZ = 0.2
ROTORPY_RATE_HZ = 100


def fly_rotorpy(duration_s: float) -> tuple[int, float]:
    """RotorPy's circle; returns (physics steps, RMS position error in m)."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    vehicle = Multirotor(quad_params)
    vehicle.initial_state["x"] = np.array([RADIUS_M, 0.0, 0.0])  # the circle's start point
    trajectory = ThreeDCircularTraj(center=np.zeros(3), radius=np.array([RADIUS_M, RADIUS_M, 0.0]),
                                    freq=np.full(3, FREQUENCY_HZ))
    env = Environment(vehicle=vehicle, controller=SE3Control(quad_params), trajectory=trajectory,
                      sim_rate=ROTORPY_RATE_HZ)
    result = env.run(t_final=duration_s, plot=False, animate_bool=False, verbose=False)
    error = np.asarray(result["state"]["x"]) - np.asarray(result["flat"]["x"])
    return len(result["time"]) - 1, float(np.sqrt(np.mean(np.sum(error**2, axis=1))))


def fly_quadsat(duration_s: float):
    """quadsat's geometric controller on the same circle; returns the run."""
    from sim_core.scenario import Scenario
    from sim_core.simulate import simulate

    scenario = Scenario(vehicle="crazyflie", controller={"type": "geometric"},
                        reference={"type": "circle", "center_m": (0.0, 0.0, 0.0), "radius_m": RADIUS_M,
                                   "period_s": 1.0 / FREQUENCY_HZ},
                        initial_state={"position_m": (RADIUS_M, 0.0, 0.0)}, duration_s=duration_s,
                        physics_rate_hz=1000, control_rate_hz=100)
    return simulate(scenario)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds (s)")
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions of quadsat (best is kept)")
    args = parser.parse_args()
    if importlib.util.find_spec("rotorpy") is None:
        print("rotorpy is not importable here, so there is nothing to compare against "
              "(this script installs nothing: `pip install rotorpy` into the environment to compare).")
        return 0

    fly_rotorpy(min(1.0, args.duration))  # imports and first-call costs
    rotorpy_wall, (rotorpy_steps, rotorpy_rms) = best_of(lambda: fly_rotorpy(args.duration), 1)
    fly_quadsat(args.duration)  # loads the compiled loop
    quadsat_wall, run = best_of(lambda: fly_quadsat(args.duration), max(1, args.repeat))
    quadsat_steps = run.scenario.steps
    error = run.states[:, :3] - run.reference[:, :3]
    quadsat_rms = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))

    rotorpy_step = rotorpy_wall / rotorpy_steps
    quadsat_step = quadsat_wall / quadsat_steps
    print(f"circle r = {RADIUS_M:g} m at {FREQUENCY_HZ:g} Hz for {args.duration:g} s")
    print(f"  RotorPy SE3Control:  {rotorpy_wall:8.3f} s wall, {rotorpy_steps:6d} physics steps "
          f"@ {ROTORPY_RATE_HZ} Hz, {rotorpy_step * 1e6:9.1f} µs/step, RMS error {rotorpy_rms:.3f} m")
    print(f"  quadsat geometric:   {quadsat_wall:8.3f} s wall, {quadsat_steps:6d} physics steps "
          f"@ {run.scenario.physics_rate_hz:g} Hz, {quadsat_step * 1e6:9.1f} µs/step, RMS error {quadsat_rms:.3f} m")
    print(f"  ratio RotorPy / quadsat: wall time {rotorpy_wall / quadsat_wall:.0f}x, "
          f"per physics step {rotorpy_step / quadsat_step:.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
