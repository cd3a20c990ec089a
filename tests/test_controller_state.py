"""get_state / set_state: a restored controller continues bit for bit."""
import json
import math
import re

import pytest

from servo_cosim.controller import ControllerParameters, FuzzyFrictionController
from servo_cosim.controller.modes import MODES
from servo_cosim.controller.trajectory import paper_profile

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
    assert restored.get_state() == json.loads(json.dumps(state))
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


def test_state_is_named_and_json_serializable():
    c = FuzzyFrictionController(ControllerParameters(mode=5, velocity_source=2, observer_discretization=2))
    c.reset()
    log = []
    drive(c, 0, 20, log)
    state = c.get_state()
    assert isinstance(state, dict)
    assert (state["state_of"], state["version"], state["mode"]) == ("FuzzyFrictionController", 3, 5)
    # the names say what each value is: the controller's own, then the mode's
    assert state["tau"] == c.tau and state["z_hat"] == c.z_hat and state["velocity"] == c.velocity
    assert state["filter_started"] is True
    assert {"z_next", "u_prev", "ramp_gain"} <= set(state)
    assert all(isinstance(x, (int, float)) for x in state.values() if not isinstance(x, str))
    assert json.loads(json.dumps(state)) == state


def test_every_mode_saves_the_state_it_declares():
    for number, mode in MODES.items():
        c = FuzzyFrictionController(ControllerParameters(mode=number))
        c.reset()
        state = c.get_state()
        names = [name for name in state if name not in ("state_of", "version", "mode")]
        assert names[-len(mode.compensation.STATE):] == list(mode.compensation.STATE), number
        assert len(c._mode_state) == len(mode.compensation.STATE), number


def _damaged(edit):
    c = FuzzyFrictionController()
    c.reset()
    state = c.get_state()
    edit(state)
    return state


@pytest.mark.parametrize("state, fragment", [
    ((1, 2, 3), "not a FuzzyFrictionController state"),
    (_damaged(lambda s: s.update(version=1)), "version 1"),
    (_damaged(lambda s: s.update(mode=5)), "mode 5"),
    (_damaged(lambda s: s.pop("z_next")), "the entries z_next missing"),
    (_damaged(lambda s: s.update(z_extra=0.0)), "the unknown z_extra"),
    (_damaged(lambda s: s.update(tau="x")), "tau = 'x' is not a number"),
    (_damaged(lambda s: s.update(filter_started=1.0)), "filter_started = 1.0 is not true or false"),
    (_damaged(lambda s: s.update(q=True)), "q = True is not a number"),
])
def test_bad_state_is_rejected_and_changes_nothing(state, fragment):
    c = FuzzyFrictionController()
    c.reset()
    log = []
    drive(c, 0, 10, log)
    before = c.get_state()
    with pytest.raises(ValueError, match=re.escape(fragment)):
        c.set_state(state)
    assert c.get_state() == before
