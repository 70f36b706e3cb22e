"""Monte Carlo and sweeps: reproducible from the seed, independent of chunking."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from sim_core.errors import ParameterError
from sim_core.uncertainty import (COUNTED_LABELS, PERCENTILES, BatchSpec, Distribution, expand, run_batch_spec, run_chunk,
                                  summarize, summarize_parts, summary_parts)

BASE = {"controller": {"type": "pd"}, "initial_state": {"position_m": [0.5, 0, 0]}, "duration_s": 1.0}


def mc(seed, runs=40, **extra):
    return BatchSpec.model_validate({"scenario": BASE, "monte_carlo": {"runs": runs, "seed": seed, **extra}})


def test_same_seed_same_results_different_seed_different():
    a, sa = run_batch_spec(mc(3), chunk_size=16)
    b, sb = run_batch_spec(mc(3), chunk_size=7)  # other chunking, same members
    c, _ = run_batch_spec(mc(4), chunk_size=16)
    assert a == b and sa == sb
    assert [m["energy_j"] for m in a] != [m["energy_j"] for m in c]


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 39), st.integers(1, 40))
def test_any_slice_matches_the_whole(start, length):
    spec = mc(11)
    whole = expand(spec)
    part = expand(spec, start, start + length)
    assert [s.plant for s in part] == [s.plant for s in whole[start:start + length]]


def test_draws_follow_the_distribution():
    spec = mc(0, runs=4000, mass_scale={"distribution": "normal", "mean": 1.0, "std": 0.05},
              inertia_scale={"distribution": "uniform", "low": 0.8, "high": 1.2})
    members = expand(spec)
    mass = np.array([m.plant.mass_scale for m in members])
    inertia = np.array([m.plant.inertia_scale for m in members])
    assert mass.mean() == pytest.approx(1.0, abs=0.005) and mass.std() == pytest.approx(0.05, rel=0.05)
    assert inertia.min() >= 0.8 and inertia.max() <= 1.2 and inertia.mean() == pytest.approx(1.0, abs=0.01)


def test_heavier_plants_sag_more_under_pd():
    spec = mc(5, runs=30, mass_scale={"distribution": "uniform", "low": 0.9, "high": 1.1})
    members = expand(spec)
    metrics = run_chunk(spec, 0, spec.size, record_every=1)
    mass = np.array([m.plant.mass_scale for m in members])
    final_z = np.array([m["final_error_m"]["z"] for m in metrics])
    assert np.corrcoef(mass, final_z)[0, 1] < -0.99  # PD has no integral action


def test_sweep_sets_the_named_field():
    spec = BatchSpec.model_validate({"scenario": BASE, "sweep": {"parameter": "plant.mass_scale", "values": [0.9, 1.0, 1.1]}})
    assert [s.plant.mass_scale for s in expand(spec)] == [0.9, 1.0, 1.1]
    spec = BatchSpec.model_validate({"scenario": BASE, "sweep": {"parameter": "initial_state.position_m.2", "values": [1, 2]}})
    assert [s.initial_state.position_m[2] for s in expand(spec)] == [1.0, 2.0]


@pytest.mark.parametrize("sweep, field", [
    ({"parameter": "plant.mass_scale", "values": [1.0, -1.0]}, "sweep.values[1]"),
    ({"parameter": "plant.warp", "values": [1.0]}, "sweep.parameter"),
    ({"parameter": "initial_state.position_m.7", "values": [1.0]}, "sweep.parameter"),
])
def test_bad_sweeps_name_the_field(sweep, field):
    with pytest.raises(ParameterError) as info:
        expand(BatchSpec.model_validate({"scenario": BASE, "sweep": sweep}))
    assert info.value.field.startswith(field)


def test_spec_needs_exactly_one_kind():
    with pytest.raises(ValidationError, match="exactly one"):
        BatchSpec.model_validate({"scenario": BASE})
    with pytest.raises(ValidationError):
        Distribution(low=2.0, high=1.0)


def test_summary_statistics():
    metrics = [{"a": float(v), "nested": {"b": 2.0 * v}, "flag": v > 2, "none": None} for v in range(1, 6)]
    s = summarize(metrics)
    assert s["a"]["mean"] == 3.0 and s["a"]["p50"] == 3.0 and s["a"]["min"] == 1.0 and s["a"]["max"] == 5.0
    assert s["a"]["std"] == pytest.approx(np.std(np.arange(1, 6), ddof=1))
    assert s["nested.b"]["mean"] == 6.0
    assert s["flag"] == {"fraction_true": 0.6, "count": 5}
    assert "none" not in s


def _summary_oracle(metrics):
    """The summary as sim_core computed it before chunks gathered their parts: every member walked at once."""
    import math

    def flat(d, prefix=""):
        for k, v in d.items():
            yield from flat(v, f"{prefix}{k}.") if isinstance(v, dict) else [(f"{prefix}{k}", v)]

    columns, flags, labels = {}, {}, {}
    for m in metrics:
        for name, value in flat(m):
            if isinstance(value, str):
                if name in COUNTED_LABELS:
                    labels.setdefault(name, {}).setdefault(value, 0)
                    labels[name][value] += 1
            elif isinstance(value, bool):
                flags.setdefault(name, []).append(value)
            elif isinstance(value, (int, float)) and math.isfinite(value):
                columns.setdefault(name, []).append(float(value))
    out = {}
    for name, values in sorted(columns.items()):
        a = np.asarray(values)
        out[name] = {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
                     "min": float(a.min()), "max": float(a.max()), "count": int(a.size),
                     **{f"p{p}": float(v) for p, v in zip(PERCENTILES, np.percentile(a, PERCENTILES))}}
    for name, values in sorted(flags.items()):
        out[name] = {"fraction_true": float(np.mean(values)), "count": len(values)}
    for name, counts in sorted(labels.items()):
        out[name] = {"counts": dict(sorted(counts.items())), "count": sum(counts.values())}
    return out


_member = st.fixed_dictionaries({}, optional={
    "energy_j": st.floats(allow_nan=True, allow_infinity=True, width=64) | st.none(),
    "rms_error_m": st.fixed_dictionaries({}, optional={"x": st.floats(-1e9, 1e9), "z": st.integers(-10, 10)}),
    "diverged": st.booleans(),
    "emulation": st.fixed_dictionaries({}, optional={"verdict": st.sampled_from(["faithful", "degraded", "failed"]),
                                                     "note": st.text(max_size=3)}),
})


@settings(max_examples=200, deadline=None)
@given(metrics=st.lists(_member, min_size=1, max_size=40), cuts=st.lists(st.integers(0, 40), max_size=6))
def test_summary_from_chunk_parts_is_the_summary_of_all_members_bit_for_bit(metrics, cuts):
    """What pool workers gather per chunk (summary_parts), combined in member order, is the summary of
    every member at once, to the last bit, however the members were cut into chunks."""
    bounds = sorted({0, len(metrics), *(c for c in cuts if c < len(metrics))})
    parts = [summary_parts(metrics[a:b]) for a, b in zip(bounds, bounds[1:])]
    expected = _summary_oracle(metrics)
    assert summarize_parts(parts) == expected
    assert summarize(metrics) == expected
    assert list(summarize_parts(parts)) == list(expected)  # numbers, then flags, then labels, each sorted by name


def test_batch_metrics_match_a_single_run():
    from sim_core.simulate import simulate

    spec = BatchSpec.model_validate({"scenario": {**BASE, "duration_s": 4.0, "reference": {"type": "step", "from_m": [0, 0, 0], "to_m": [0, 0, 1], "at_s": 0.5}},
                                     "monte_carlo": {"runs": 3, "seed": 1}})
    batch = run_chunk(spec, 0, 3)
    single = simulate(expand(spec, 1, 2)[0]).metrics
    assert batch[1]["rms_error_m"] == single["rms_error_m"]  # accumulated over every step either way
    assert batch[1]["steady_state_error_m"]["z"] == pytest.approx(single["steady_state_error_m"]["z"], rel=1e-3)
    assert batch[1]["overshoot_percent"]["z"] == pytest.approx(single["overshoot_percent"]["z"], rel=1e-2, abs=1e-3)


def test_members_fly_their_own_plant_after_the_base_plant_was_derived():
    """The base scenario's plant vehicle, once derived (validation does so), is not copied into the
    members: each member flies the nominal vehicle scaled by its own draw, in this process and
    after the spec travels to a worker by pickle."""
    import pickle

    from sim_core.simulate import build_controller, pack_batch

    spec = mc(5, runs=6)
    nominal_mass = spec.scenario.plant_vehicle.mass_kg  # derives and caches the base's plant
    for travelled in (spec, pickle.loads(pickle.dumps(spec))):
        members = expand(travelled)
        scales = np.array([m.plant.mass_scale for m in members])
        assert np.ptp(scales) > 0.01
        packed = pack_batch(members, [build_controller(m) for m in members])
        np.testing.assert_array_equal(packed.plant[:, 0], nominal_mass * scales)
        energies = [m["energy_j"] for m in run_chunk(travelled, 0, len(members))]
        assert len(set(energies)) == len(energies)  # the heavier plants need more power


def test_a_copy_with_an_update_derives_its_own_cached_values():
    from sim_core.satellite.specification import LabSpec
    from sim_core.scenario import Scenario

    base = Scenario()
    assert base.plant_vehicle.mass_kg == base.nominal_vehicle.mass_kg
    heavy = base.model_copy(update={"plant": base.plant.model_copy(update={"mass_scale": 1.5})})
    assert heavy.plant_vehicle.mass_kg == 1.5 * base.nominal_vehicle.mass_kg
    assert base.model_copy().plant_vehicle is base.plant_vehicle  # no update: still valid, kept
    lab = LabSpec()
    swapped = lab.model_copy(update={"lab_axes": tuple(reversed(lab.lab_axes))})
    np.testing.assert_array_equal(swapped.lab_from_lvlh, lab.lab_from_lvlh[::-1])


def test_a_copy_keeps_the_cached_values_its_update_does_not_touch():
    from sim_core.scenario import Scenario

    base = Scenario()
    nominal, plant = base.nominal_vehicle, base.plant_vehicle
    renamed = base.model_copy(update={"name": "other", "seed": 3})
    assert renamed.nominal_vehicle is nominal and renamed.plant_vehicle is plant
    replanted = base.model_copy(update={"plant": base.plant.model_copy(update={"mass_scale": 1.1})})
    assert replanted.nominal_vehicle is nominal and replanted.plant_vehicle is not plant
    revehicled = base.model_copy(update={"vehicle": base.vehicle.model_copy(update={"mass_kg": 0.7})})
    assert revehicled.nominal_vehicle.mass_kg == 0.7 and revehicled.plant_vehicle.mass_kg == 0.7


def test_an_impossible_draw_names_its_member_within_any_slice():
    from sim_core.uncertainty import _draw_plants

    spec = mc(2, runs=40, mass_scale={"distribution": "uniform", "low": 1.0, "high": 2.0})
    limit = spec.scenario.nominal_vehicle.thrust_to_weight  # a heavier plant cannot lift itself
    drawn = _draw_plants(spec.monte_carlo)[0]["mass_scale"]
    assert (drawn[:7] >= limit).any() and (drawn[7:] < limit).any()
    first = next(i for i in range(7, 40) if drawn[i] >= limit)
    with pytest.raises(ParameterError) as info:
        expand(spec, 7, 40)
    assert info.value.location == ("monte_carlo", "mass_scale")
    assert info.value.message.startswith(f"member {first}:") and "thrust-to-weight" in info.value.message


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), runs=st.integers(1, 60),
       mass_high=st.floats(1.0, 3.0), thrust_low=st.floats(0.05, 1.0), inertia_std=st.floats(0.0, 0.6))
def test_check_draws_names_the_first_member_that_a_one_by_one_check_refuses(seed, runs, mass_high, thrust_low, inertia_std):
    """``POST /api/batches`` checks a Monte Carlo without building its members (check_draws): it refuses
    exactly when some member, built and validated on its own as a plain scenario, is impossible, and
    names the first such member and the drawn field."""
    from sim_core.scenario import Scenario
    from sim_core.uncertainty import _draw_plants, check_draws

    spec = mc(seed, runs=runs, mass_scale={"distribution": "uniform", "low": 0.5, "high": mass_high},
              thrust_coefficient_scale={"distribution": "uniform", "low": thrust_low, "high": 1.5},
              inertia_scale={"mean": 1.0, "std": inertia_std, "low": 0.05, "high": 3.0})
    drawn = _draw_plants(spec.monte_carlo)[0]
    first = None
    for i in range(runs):
        member = Scenario.model_validate({**BASE, "plant": {k: float(v[i]) for k, v in drawn.items()}})
        try:
            member.plant_vehicle  # noqa: B018
        except ParameterError as exc:
            first = (i, exc.location[1:], exc.message)
            break
    if first is None:
        check_draws(spec)
        assert len(expand(spec)) == runs
        return
    with pytest.raises(ParameterError) as info:
        check_draws(spec)
    assert info.value.location == ("monte_carlo", *first[1])
    assert info.value.message == f"member {first[0]}: {first[2]}"
