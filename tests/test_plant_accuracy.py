"""LuGre plant against an independent stiff reference (scipy Radau, rtol 1e-11).

Short window of the replay in ``benchmarks/plant_accuracy.py`` (which prints the full
figures): 1 s of recorded PD torque with sticking at rest, break-away, sliding up to
~0.48 rad/s, stopping, and a reversal after the pause. Bars: |dq| <= 1e-6 rad,
|dqd| <= 1e-4 rad/s at every 1 ms point, for communication steps of 0.1 ms and 1 ms.
"""
import importlib.util
import os

import numpy as np
import pytest

from plant import JointParameters

_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks", "plant_accuracy.py")
_spec = importlib.util.spec_from_file_location("plant_accuracy_benchmark", _PATH)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

WINDOW = 1.0  # [s]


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
    from plant.friction import lugre_rates
    p = JointParameters()
    model = bench.LuGreReference(p)
    for v, z, tau in ((0.3, 1e-5, 0.02), (-0.01, -4e-5, 0.0), (1e-6, 5e-5, 0.07), (0.0, 2e-5, -0.01)):
        f = model.rhs(0.0, np.array([0.0, v, z]), tau)
        r = lugre_rates(v, z, tau, p)
        assert f[1] == pytest.approx(r[0], rel=1e-12, abs=1e-12)
        assert f[2] == pytest.approx(r[1], rel=1e-12, abs=1e-18)
