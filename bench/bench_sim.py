"""Speed of the simulation core: the vectorised batch loop against the reference loop, in one run.

    python bench/bench_sim.py [--repeat 3] [--sizes 1,10,100,1000,10000] [--controllers pd,lqr]

Prints figures and asserts nothing about speed (machines are shared and noisy: compare the ratios printed by
one run, not absolute figures across runs).

- single run: 10 s at 1 kHz physics, 100 Hz closed-loop control (PD), end to end against the
  compiled loop's own time (``BatchResult.wall_time_s``), with either kernel;
- batch throughput: vehicle-steps per second of the compiled loop alone (wall time, and CPU time
  over all threads, which a loaded machine disturbs less; the kernels take turns call by call) for
  N = 1 … 10,000 members, for every controller kind, with the reference kernel (``sim_core.integrate.run_batch``, today's loop) and
  the vectorised one (``sim_core.integrate_vectorised``) side by side and their ratio; Monte Carlo
  style (plants drawn around the nominal, one controller design, records kept sparse); calm for
  every controller, then with sensor noise and gusts (the random draws of every control step,
  the same for every controller) for the first one;
- end to end: the same batches through ``simulate_batch`` including packing, for the largest N;
- a list of scenarios: N members validated one by one (as a JSON list arrives) and given to
  ``simulate_batch`` without designs, for PD and LQR side by side: the designs are made once per
  distinct nominal vehicle, settings and design context (``build_controllers``), so LQR runs at
  about PD's throughput (the ratio printed), where designing per member once cost LQR 94 % of its time.
- the satellite's twin: an in-the-loop emulation (the default circumnavigation, 30 s of lab flight)
  end to end, the twin alone (:func:`sim_core.satellite.judge.fly_satellite_twin`) and the metrics
  that fly it, as ratios to the flight (``--twin-only`` runs just this part).
Compile time is excluded: each kernel runs once before it is timed.
"""
from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from sim_core.controllers.registry import REGISTRY
from sim_core.integrate import A_STEPS, ACCUMULATOR_SIZE, BatchArrays, ChunkArrays
from sim_core.scenario import Scenario
from sim_core.simulate import KERNELS as KERNEL_FUNCTIONS
from sim_core.simulate import RECORD_SIZE, build_controller, pack_batch, simulate, simulate_batch

KERNELS = ("reference", "vectorised")
NOISE = {"gust_std_m_s": 0.5, "position_noise_m": 0.01, "velocity_noise_m_s": 0.02, "attitude_noise_rad": 0.002,
         "rate_noise_rad_s": 0.01}


def best_of(fn, repeat: int) -> tuple[float, object]:
    """Smallest wall time of ``repeat`` calls and the result of that call."""
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        elapsed = time.perf_counter() - start
        if elapsed < best:
            best, result = elapsed, out
    return best, result


def duration_for(n: int) -> float:
    """Simulated seconds per member: 2 million physics steps in all from N = 100 on (20 s per member below)."""
    return min(20.0, max(0.2, 2000.0 / n))


def members(controller: str, n: int, disturbed: bool) -> tuple[list[Scenario], list]:
    base = Scenario(controller={"type": controller}, initial_state={"position_m": (1.0, 0.5, -0.5)},
                    duration_s=duration_for(n), physics_rate_hz=1000, control_rate_hz=100,
                    disturbances=NOISE if disturbed else {})
    rng = np.random.default_rng(0)
    scenarios = [base.model_copy(update={"plant": base.plant.model_copy(update={"mass_scale": float(m)}),
                                         "seed": i})
                 for i, m in enumerate(rng.normal(1.0, 0.05, n))]
    design = build_controller(base)
    return scenarios, [design] * n


def single_run(repeat: int) -> None:
    scenario = Scenario(controller={"type": "pd"}, initial_state={"position_m": (1.0, 0.5, -0.5)},
                        duration_s=10.0, physics_rate_hz=1000, control_rate_hz=100)
    for kernel in KERNELS:
        simulate(scenario, kernel=kernel)  # compile / load the cache
        wall, run = best_of(lambda: simulate(scenario, kernel=kernel), repeat)
        loop = run.batch.wall_time_s
        print(f"single run, 10 s @ 1 kHz PD, {kernel:>10}: {wall * 1e3:6.1f} ms end to end, "
              f"{loop * 1e3:6.1f} ms in the compiled loop (end to end / loop {wall / loop:.2f}), "
              f"real-time factor {10.0 / wall:.0f}x")


def time_kernels(scenarios: list[Scenario], designs: list, repeat: int) -> dict[str, tuple[float, float, float]]:
    """Per kernel: best wall time and best CPU time (s, all threads) of the compiled loop alone over the
    whole run, and the vehicle-steps it computed (members that diverge stop early, so these are counted).

    The batch is packed once (``pack_batch``, as ``simulate_batch`` does) and every call starts from
    fresh copies of what the loop carries, with one recorded row at the start and one at the end. The
    kernels take turns, call by call, so that a change of load on a shared machine falls on both.
    """
    first = scenarios[0]
    packed = pack_batch(scenarios, designs)
    ref = packed.sample_reference(np.arange(first.steps + 1) * first.physics_dt_s)
    n = len(scenarios)
    walls: dict[str, list[float]] = {k: [] for k in KERNELS}
    cpus: dict[str, list[float]] = {k: [] for k in KERNELS}
    steps: dict[str, float] = {}
    for _ in range(repeat + 1):  # the first call of each compiles or loads the cache
        for kernel in KERNELS:
            state, memory, gust, emu_mem = (packed.state.copy(), packed.memory.copy(), packed.gust.copy(),
                                            packed.emulation_memory.copy())
            rec = np.empty((n, 2, RECORD_SIZE))
            sat = np.zeros((n, 2, 3))
            acc = np.zeros((n, ACCUMULATOR_SIZE))
            status = np.zeros((n, 2))
            wall0, cpu0 = time.perf_counter(), time.process_time()
            KERNEL_FUNCTIONS[kernel](
                BatchArrays(state, packed.plant, packed.nominal, packed.disturbances, packed.seeds, packed.kinds,
                            packed.parameters, packed.parameter_index, memory, gust, packed.emulation, emu_mem, acc,
                            status),
                ChunkArrays(ref, rec, sat, first.physics_dt_s, first.substeps, 0, first.control_steps, first.steps,
                            packed.limits.copy()))
            walls[kernel].append(time.perf_counter() - wall0)
            cpus[kernel].append(time.process_time() - cpu0)
            steps[kernel] = float(acc[:, A_STEPS].sum())
    return {k: (min(walls[k][1:]), min(cpus[k][1:]), steps[k]) for k in KERNELS}


def throughput(controllers: list[str], sizes: list[int], repeat: int, disturbed: bool) -> None:
    label = "noise + gusts" if disturbed else "calm"
    print(f"\nbatch throughput, {label}: M vehicle-steps/s of the compiled loop (wall, {numba.get_num_threads()} "
          f"threads) and CPU ns per vehicle-step (all threads); ratio = vectorised / reference")
    print(f"{'controller':>13} {'N':>6} | {'reference':>9} {'vectorised':>10} {'ratio':>6} | "
          f"{'ref ns':>7} {'vec ns':>7} {'ratio':>6}")
    for controller in controllers:
        for n in sizes:
            scenarios, designs = members(controller, n, disturbed)
            timed = time_kernels(scenarios, designs, repeat)
            (w_ref, c_ref, steps), (w_vec, c_vec, steps_vec) = timed["reference"], timed["vectorised"]
            assert steps == steps_vec, "the kernels computed different runs"
            print(f"{controller:>13} {n:>6} | {steps / w_ref / 1e6:9.2f} {steps / w_vec / 1e6:10.2f} "
                  f"{w_ref / w_vec:6.2f} | {c_ref / steps * 1e9:7.0f} {c_vec / steps * 1e9:7.0f} {c_ref / c_vec:6.2f}")


def end_to_end(n: int, repeat: int) -> None:
    scenarios, designs = members("pd", n, False)
    steps = n * scenarios[0].steps
    print(f"\nend to end simulate_batch (packing included), PD, N={n}:")
    for kernel in KERNELS:
        simulate_batch(scenarios[:1], record_every=scenarios[0].steps, kernel=kernel)
        wall, batch = best_of(lambda: simulate_batch(scenarios, record_every=scenarios[0].steps,
                                                     controllers=designs, kernel=kernel), max(1, repeat // 2))
        print(f"  {kernel:>10}: {steps / wall / 1e6:6.2f} M vehicle-steps/s ({wall * 1e3:.0f} ms, "
              f"of which {batch.wall_time_s * 1e3:.0f} ms in the compiled loop)")


def list_of_scenarios(n: int, repeat: int, controllers: tuple[str, ...] = ("pd", "lqr")) -> None:
    """``simulate_batch`` of N scenarios validated one by one, each controller designed by the batch itself."""
    duration = duration_for(n)
    rng = np.random.default_rng(0)
    masses = rng.normal(1.0, 0.05, n)
    print(f"\nlist of {n} scenarios (validated one by one, no designs given), end to end simulate_batch, "
          f"{duration:g} s each:")
    rates = {}
    for controller in controllers:
        scenarios = [Scenario.model_validate({"controller": {"type": controller}, "plant": {"mass_scale": float(m)},
                                              "initial_state": {"position_m": (1.0, 0.5, -0.5)}, "seed": i,
                                              "duration_s": duration, "physics_rate_hz": 1000, "control_rate_hz": 100})
                     for i, m in enumerate(masses)]
        steps = n * scenarios[0].steps
        simulate_batch(scenarios[:64], record_every=scenarios[0].steps)  # compile / load the batch loop
        wall, batch = best_of(lambda: simulate_batch(scenarios, record_every=scenarios[0].steps), max(1, repeat // 2))
        rates[controller] = steps / wall
        designs = len({id(c) for c in batch.controllers})
        print(f"  {controller:>10}: {steps / wall / 1e6:6.2f} M vehicle-steps/s ({wall * 1e3:.0f} ms, of which "
              f"{batch.wall_time_s * 1e3:.0f} ms in the compiled loop; {designs} design(s))")
    first, *others = controllers
    for other in others:
        print(f"  {first} / {other} throughput: {rates[first] / rates[other]:.2f}")
def twin_cost(repeat: int) -> None:
    from sim_core.satellite.emulation import emulation_scenario
    from sim_core.satellite.judge import fly_satellite_twin
    from sim_core.satellite.request import MappingRequest

    scenario = emulation_scenario(MappingRequest(), controller="integral_lqr")
    simulate(scenario)
    flight, run = best_of(lambda: simulate(scenario), repeat)
    twin, _ = best_of(lambda: fly_satellite_twin(scenario.reference, run), repeat)
    metrics, _ = best_of(lambda: scenario.reference.extra_metrics(run), repeat)
    print(f"\nsatellite twin (in-the-loop circumnavigation, {scenario.duration_s:g} s lab, {scenario.control_steps} control steps):")
    print(f"  flight (simulate, metrics excluded): {flight * 1e3:8.2f} ms")
    print(f"  twin alone:                          {twin * 1e3:8.2f} ms  ({twin / flight:.3f} of the flight)")
    print(f"  emulation metrics (twin included):   {metrics * 1e3:8.2f} ms  ({metrics / flight:.3f} of the flight)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--sizes", default="1,10,100,1000,10000", help="comma-separated batch sizes")
    parser.add_argument("--controllers", default=",".join(["pd"] + sorted(set(REGISTRY) - {"pd"})),
                        help="comma-separated types (the first one also flies with noise and gusts)")
    parser.add_argument("--list-only", action="store_true", help="only the list-of-scenarios batch (largest size, at most 1000)")
    parser.add_argument("--twin-only", action="store_true", help="only the satellite twin's cost")
    args = parser.parse_args()
    if args.twin_only:
        twin_cost(args.repeat)
        return
    sizes = [int(s) for s in args.sizes.split(",")]
    controllers = args.controllers.split(",")
    if args.list_only:
        list_of_scenarios(min(max(sizes), 1000), args.repeat)
        return
    single_run(args.repeat)
    throughput(controllers, sizes, args.repeat, disturbed=False)
    throughput(controllers[:1] if len(controllers) > 1 else controllers, sizes, args.repeat, disturbed=True)
    end_to_end(max(sizes), args.repeat)
    list_of_scenarios(min(max(sizes), 1000), args.repeat)
    twin_cost(args.repeat)


if __name__ == "__main__":
    main()
