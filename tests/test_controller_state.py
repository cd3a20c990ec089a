"""get_state / set_state: a restored controller continues bit for bit."""
import json
import math

import pytest

from controller import ControllerParameters, FuzzyFrictionController
from controller.trajectory import paper_profile

H = 1e-3


def drive(c, k0, k1, log):
    """Feed the paper trajectory and a fake joint lagging it; record every output."""
    for k in range(k0, k1):
        t = k * H
        q_r, qd_r, qdd_r = paper_profile(t + 20.0, 1.0, 0.1, 10.0)
        c.q_ref, c.qd_ref, c.qdd_ref = q_r, qd_r, qdd_r
        c.q = q_r - 1e-4 * math.sin(7 * t)
        c.qd = qd_r - 7e-4 * math.cos(7 * t)
        c.step(H if k % 3 else 0.9 * H)  # uneven steps exercise h_prev
        log.append((c.tau, c.z_hat, c.friction_estimate, c.tracking_error))


@pytest.mark.parametrize("mode,velocity_source,discretization",
                         [(3, 1, 1), (3, 2, 2), (2, 2, 1), (5, 1, 2), (5, 2, 1), (1, 2, 1), (4, 1, 1)])
def test_continuation_is_exact(mode, velocity_source, discretization):
    p = ControllerParameters(mode=mode, velocity_source=velocity_source, observer_discretization=discretization,
                             z_hat0=1e-5)
    reference = FuzzyFrictionController(p)
    reference.reset()
    full = []
    drive(reference, 0, 400, full)

    first = FuzzyFrictionController(p)
    first.reset()
    part = []
    drive(first, 0, 250, part)
    state = first.get_state()
    restored = FuzzyFrictionController(ControllerParameters(mode=mode, velocity_source=velocity_source,
                                                            observer_discretization=discretization, z_hat0=1e-5))
    restored.set_state(json.loads(json.dumps(state)))  # JSON round trip
    assert restored.get_state() == tuple(json.loads(json.dumps(state)))
    assert (restored.tau, restored.z_hat) == (first.tau, first.z_hat)
    drive(restored, 250, 400, part)
    assert part == full


def test_state_can_rewind_the_same_instance():
    c = FuzzyFrictionController()
    c.reset()
    log = []
    drive(c, 0, 100, log)
    saved = c.get_state()
    after = []
    drive(c, 100, 150, after)
    c.set_state(saved)
    again = []
    drive(c, 100, 150, again)
    assert again == after


def test_state_is_flat_and_json_serializable():
    c = FuzzyFrictionController()
    c.reset()
    state = c.get_state()
    assert isinstance(state, tuple)
    assert all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in state)
    json.dumps(state)


def test_bad_state_is_rejected():
    c = FuzzyFrictionController()
    with pytest.raises(ValueError):
        c.set_state((1, 2, 3))
    state = list(c.get_state())
    state[0] = 99
    with pytest.raises(ValueError):
        c.set_state(state)
