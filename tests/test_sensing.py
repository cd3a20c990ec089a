"""The joint's measurement noise (plant/sensing.py), in the core and through the FMU.

Same seed, same sequence (in a second instance, after fmi2Reset); different
seeds differ; a saved state (also serialized to bytes) continues the sequence
bit for bit; the noise's standard deviation is what the parameter says; with
the default zero noise the readings are exactly the quantized position and the
velocity, so every earlier result stands; a damaged generator state is refused.
"""
import json
import math
import statistics

import pytest

from fmi_driver import ERROR, OK, Driver
from servo_cosim.plant import FrictionJoint, JointParameters
from servo_cosim.plant.sensing import Sensing

H = 1e-3
NOISY = {"position_noise_std": 2e-5, "velocity_noise_std": 1e-3, "noise_seed": 11}


@pytest.fixture(scope="module")
def joint_fmu(extracted_fmus):
    return extracted_fmus["FrictionJoint"]


def readings(d, k0, n):
    rows = []
    for k in range(k0, k0 + n):
        d.set_inputs({"tau": 0.07 * math.sin(2 * math.pi * 2.0 * k * H)})
        d.ok("doStep", k * H, H)
        rows.append(tuple(d.get(["q", "q_measured", "qd", "qd_measured"])))
    return rows


def test_the_same_seed_gives_the_same_sequence_in_two_instances_and_after_reset(joint_fmu):
    first, second = Driver(*joint_fmu, instance_name="a"), Driver(*joint_fmu, instance_name="b")
    assert first.start(NOISY)[0] == OK and second.start(NOISY)[0] == OK
    expected = readings(first, 0, 300)
    assert readings(second, 0, 300) == expected
    assert all(q != qm and qd != qdm for q, qm, qd, qdm in expected)  # there is noise on both
    first.ok("reset")
    assert first.start(NOISY)[0] == OK
    assert readings(first, 0, 300) == expected
    first.ok("reset")
    assert first.start({**NOISY, "noise_seed": 12})[0] == OK
    other = readings(first, 0, 300)
    assert [row[1] for row in other] != [row[1] for row in expected]
    assert [row[3] for row in other] != [row[3] for row in expected]
    first.free()
    second.free()


def test_a_restored_state_continues_the_noise_bit_for_bit(joint_fmu):
    d = Driver(*joint_fmu)
    assert d.start(NOISY)[0] == OK
    readings(d, 0, 100)
    saved = d.ok("getFMUstate")
    expected = readings(d, 100, 200)
    d.ok("setFMUstate", saved)
    assert readings(d, 100, 200) == expected
    other = Driver(*joint_fmu, instance_name="other")
    other.ok("setFMUstate", other.ok("deSerializeFMUstate", d.ok("serializeFMUstate", saved)))
    assert readings(other, 100, 200) == expected
    d.free()
    other.free()


@pytest.mark.parametrize("edit, fragment", [
    (lambda core: core.__setitem__(-5, 2 ** 32), "is not a 32-bit unsigned integer"),
    (lambda core: core.__setitem__(-5, 1.5), "is not a 32-bit unsigned integer"),
    (lambda core: core.__setitem__(-1, 625), "index = 625"),
    (lambda core: core.__setitem__(slice(-625, -1), [0] * 624), "all 0"),
])
def test_a_damaged_generator_state_is_refused_and_changes_nothing(joint_fmu, edit, fragment):
    d = Driver(*joint_fmu)
    assert d.start(NOISY)[0] == OK
    readings(d, 0, 10)
    good = d.ok("serializeFMUstate", d.ok("getFMUstate"))
    header, _, body = good.partition(b"{")
    state = json.loads(b"{" + body)
    edit(state["core"])
    outcome, messages, _ = d.call("setFMUstate", d.ok("deSerializeFMUstate", header + json.dumps(state).encode()))
    assert outcome == ERROR and any(fragment in m for m in messages), messages
    d.ok("setFMUstate", d.ok("deSerializeFMUstate", good))
    d.free()


@pytest.mark.parametrize("law", [1, 3])
def test_the_noise_has_the_standard_deviation_it_is_given(law):
    std_q, std_v = 1e-4, 2e-3
    joint = FrictionJoint(JointParameters(friction_model=law, position_noise_std=std_q,
                                          velocity_noise_std=std_v, noise_seed=3))
    joint.tau = 0.01 * (law == 3)
    position, velocity = [], []
    for _ in range(100_000):
        joint.step(H)
        position.append(joint.q_measured - joint.q)
        velocity.append(joint.qd_measured - joint.qd)
    assert abs(statistics.pstdev(position) / std_q - 1.0) < 0.02
    assert abs(statistics.pstdev(velocity) / std_v - 1.0) < 0.02
    assert abs(statistics.fmean(position)) < 4 * std_q / math.sqrt(len(position))


def test_the_noise_comes_before_the_quantization():
    resolution = 2 * math.pi / 2 ** 12
    sensing = Sensing(resolution, resolution, 0.0, 1)
    values = {sensing.read(0.3, 0.0)[0] for _ in range(2000)}
    assert all(abs(v / resolution - round(v / resolution)) < 1e-9 for v in values)
    assert len(values) > 3  # noise of one count moves the reading across several counts


def test_without_noise_the_readings_are_the_quantized_position_and_the_velocity():
    resolution = 1e-4
    joint = FrictionJoint(JointParameters(encoder_resolution=resolution))
    joint.tau = 0.07
    for _ in range(300):
        joint.step(H)
        assert joint.q_measured == resolution * math.floor(joint.q / resolution + 0.5)
        assert joint.qd_measured == joint.qd
    state = joint.get_state()
    silent = FrictionJoint(JointParameters(encoder_resolution=resolution, noise_seed=99))
    assert silent.state_by_name()["sensing"][2:] != joint.state_by_name()["sensing"][2:]  # another seed, another generator ...
    silent.set_state(state)
    silent.step(H)
    joint.step(H)
    assert silent.q_measured == joint.q_measured  # ... which zero noise never uses
