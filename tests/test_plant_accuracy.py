"""LuGre plant against an independent stiff reference (scipy Radau, rtol 1e-11).

Short window of the replay in ``benchmarks/plant_accuracy.py`` (which prints the full
figures): 1 s of recorded PD torque with sticking at rest, break-away, sliding up to
~0.48 rad/s, stopping, and a reversal after the pause. Bars: |dq| <= 1e-6 rad,
|dqd| <= 1e-4 rad/s at every 1 ms point, for communication steps of 0.1 ms and 1 ms.
"""
import copy
import importlib.util
import os

import numpy as np
import pytest

from servo_cosim.plant import JointParameters

_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks", "plant_accuracy.py")
_spec = importlib.util.spec_from_file_location("plant_accuracy_benchmark", _PATH)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

WINDOW = 1.0  # [s]
#: The plant's tolerances for a convergence check against the event-located references.
TIGHT = {"rel_tol": 1e-12, "abs_tol_q": 1e-15, "abs_tol_qd": 1e-13}


@pytest.fixture(scope="module")
def replay():
    p = JointParameters()
    torques = bench.record_torque(p, WINDOW)
    reference = bench.reference_replay(p, torques, bench.RECORD_STEP)
    return p, torques, reference


def test_replay_window_is_demanding(replay):
    _, torques, ref = replay
    v = ref[:, 1]
    assert np.abs(v).max() > 0.4  # fast sliding
    assert np.sum(np.abs(v) < 1e-4) > 100  # sticking phases
    assert v.min() < -0.01 and v.max() > 0.01  # both directions
    assert np.abs(torques).max() > 0.06  # beyond break-away


@pytest.mark.parametrize("comm_step", [1e-4, 1e-3])
def test_lugre_plant_matches_the_reference(replay, comm_step):
    p, torques, ref = replay
    got = bench.plant_replay(p, torques, bench.RECORD_STEP, comm_step)[0]
    assert np.abs(got[:, 0] - ref[:, 0]).max() <= 1e-6
    assert np.abs(got[:, 1] - ref[:, 1]).max() <= 1e-4


def test_reference_model_agrees_with_the_plant_rates():
    """The reference's own right-hand side (written in numpy) equals friction.lugre_rates."""
    from servo_cosim.plant.friction import lugre_rates
    p = JointParameters()
    model = bench.LuGreReference(p)
    for v, z, tau in ((0.3, 1e-5, 0.02), (-0.01, -4e-5, 0.0), (1e-6, 5e-5, 0.07), (0.0, 2e-5, -0.01)):
        f = model.rhs(0.0, np.array([0.0, v, z]), tau)
        r = lugre_rates(v, z, tau, p)
        assert f[1] == pytest.approx(r[0], rel=1e-12, abs=1e-12)
        assert f[2] == pytest.approx(r[1], rel=1e-12, abs=1e-18)


def test_each_law_is_measured_on_a_history_that_moves_its_joint():
    """A LuGre history stays below the static law's break-away level; the static law's own does not."""
    from servo_cosim.plant import LUGRE, STATIC
    from servo_cosim.plant.friction import breakaway_holds
    lugre_torques, _ = bench.record_history("profile", LUGRE, 4.0)
    static_torques, p = bench.record_history("profile", STATIC, 4.0)
    assert p.friction_model == STATIC
    # Replayed into the static law, the LuGre history never breaks the joint loose.
    assert all(breakaway_holds(float(tau), p) for tau in lugre_torques)
    assert not all(breakaway_holds(float(tau), p) for tau in static_torques)
    states = bench.plant_replay(p, static_torques, bench.RECORD_STEP, bench.RECORD_STEP)[0]
    assert np.mean(np.abs(states[:, 1]) > bench.MOVING_SPEED) > 0.2


def test_profile_history_of_lugre_is_the_default_parameters_recording():
    from servo_cosim.plant import LUGRE
    torques, p = bench.record_history("profile", LUGRE, 4.0)
    assert np.array_equal(torques, bench.record_torque(JointParameters(), bench.profile_duration()))
    assert vars(p) == vars(JointParameters())


def test_scenario_history_is_recorded_with_the_law_in_the_loop():
    from servo_cosim.plant import LUGRE, STATIC
    lugre, p_lugre = bench.scenario_torque("step", 0.3)
    static, p_static = bench.scenario_torque("step", 0.3, STATIC)
    assert p_lugre.friction_model == LUGRE and p_static.friction_model == STATIC
    assert not np.array_equal(lugre, static)  # the loop saw the other law's motion
    assert np.array_equal(bench.scenario_torque("step", 0.3, LUGRE)[0], lugre)


def test_histories_recorded_with_the_scenarios_own_plant_are_the_same_for_every_law():
    from servo_cosim.plant import LOCAL_TS, LUGRE
    own, p_own = bench.record_history("step", LOCAL_TS, 4.0, recorded_with="scenario")
    lugre, _ = bench.record_history("step", LUGRE, 4.0)
    assert np.array_equal(own, lugre)  # the scenario's LuGre loop, whatever the law replayed
    assert p_own.friction_model == LOCAL_TS
    ts_loop, _ = bench.record_history("step", LOCAL_TS, 4.0, recorded_with="law")
    assert not np.array_equal(ts_loop, lugre)


def test_a_row_where_the_joint_rests_is_marked_and_named_in_the_summary(tmp_path, monkeypatch):
    from servo_cosim.plant import STATIC
    monkeypatch.setattr(bench, "CACHE", str(tmp_path))
    p = bench.with_law(JointParameters(), STATIC)
    resting = bench.compare(p, np.full(50, 0.5 * p.Fs_pos), bench.RECORD_STEP)
    assert resting["vacuous"] and resting["moving_share"] == 0.0
    moving = bench.compare(p, np.full(50, 1.5 * p.Fs_pos), bench.RECORD_STEP)
    assert not moving["vacuous"] and moving["moving_share"] > 0.5
    resting.update(history="rest", law="static")
    moving.update(history="push", law="static")
    summary = bench.summarize([resting, moving])
    assert summary["static"]["vacuous_rows"] == ["rest 1 ms"]


def tight_plant_replay(p, torques):
    """The plant's states at the end of each 1 ms hold, with the tolerances of TIGHT."""
    tight = copy.deepcopy(p)
    for name, value in TIGHT.items():
        setattr(tight, name, value)
    return bench.plant_replay(tight, torques, bench.RECORD_STEP, bench.RECORD_STEP)[0]


def test_static_reference_agrees_with_the_plant_at_tight_tolerances():
    """The event-located static reference and the plant (rel_tol 1e-12) share sticks and reversals."""
    from servo_cosim.plant import STATIC
    torques, p = bench.record_history("profile", STATIC, 4.0)
    torques = torques[:1200]  # rest, break-away, sliding at 0.5 rad/s, stick, the other way
    ref = bench.StaticReference(p).replay(torques, bench.RECORD_STEP)
    assert np.mean(np.abs(ref[:, 1]) > bench.MOVING_SPEED) > 0.3 and np.sum(ref[:, 1] == 0.0) > 100
    plant = tight_plant_replay(p, torques)
    assert np.abs(plant[:, 0] - ref[:, 0]).max() <= 1e-11
    assert np.abs(plant[:, 1] - ref[:, 1]).max() <= 1e-9


def test_gms_reference_agrees_with_the_plant_at_tight_tolerances():
    """The event-located GMS reference (written from the law alone) and the plant at rel_tol 1e-12."""
    from servo_cosim.plant import GMS
    torques, p = bench.record_history("profile", GMS, 4.0)
    torques = torques[:1200]  # rest, break-away element by element, sliding, stick, the other way
    ref = bench.GMSReference(p).replay(torques, bench.RECORD_STEP)
    assert np.mean(np.abs(ref[:, 1]) > bench.MOVING_SPEED) > 0.3 and ref[:, 1].min() < -0.1
    plant = tight_plant_replay(p, torques)
    assert np.abs(plant[:, 0] - ref[:, 0]).max() <= 1e-8
    assert np.abs(plant[:, 1] - ref[:, 1]).max() <= 1e-6
    assert np.abs(plant[:, 2] - ref[:, 2]).max() <= 1e-8  # sum F_i / sigma0: the elements agree


def test_gms_reference_element_sticks_and_slips():
    """Below the weakest element's level the joint only deflects; a torque beyond Fs slides it."""
    from servo_cosim.plant import GMS
    p = bench.with_law(JointParameters(), GMS)
    weakest = p.gms_fraction[0] * p.Fs_pos  # the first element's share of the static level
    tau = 0.5 * weakest
    resting = bench.GMSReference(p).replay(np.full(300, tau), bench.RECORD_STEP)
    assert p.z0 == 0.0 and p.q0 == 0.0  # the elements start unloaded
    k_total = sum(p.gms_stiffness[:p.gms_n_elements])
    # All elements stick: a spring of the summed stiffness, settling (sigma2 damps it).
    assert resting[-1, 0] == pytest.approx(tau / k_total, rel=1e-3)
    assert abs(resting[-1, 1]) < 1e-5
    sliding = bench.GMSReference(p).replay(np.full(200, 1.5 * p.Fs_pos), bench.RECORD_STEP)
    assert sliding[-1, 1] > 0.1


def test_reference_tolerances_reach_the_solver(replay):
    """The reference at the plant's own tolerances differs from the tight one, within the bars here."""
    from servo_cosim.plant.integrator import scaled_tolerances
    p, torques, ref = replay
    n = 300
    loose = bench.reference_replay(p, torques[:n], bench.RECORD_STEP, tolerances=scaled_tolerances(p))
    d = np.abs(loose - ref[:n])
    assert 0.0 < d[:, 1].max() <= 1e-4
    assert bench.fraction_of_bars(loose, ref[:n]) == (d[:, 0].max() / 1e-6, d[:, 1].max() / 1e-4)
