"""CoreSlave.get_real / set_real (fmu_src/core_slave.py), the slaves' per-step accessors.

get_real caches a reader per tuple of port references after the first call;
every later call must return what the uncached path returns, for ports,
parameters and mixes of both, and unknown references must still fail with
the message naming the reference.
"""
import pytest

import build_fmus


def slave(name="FrictionJoint"):
    cls = build_fmus.slave_class(name)
    instance = cls(instance_name="probe", resources="", logger=None, visible=False)
    instance.setup_experiment(0.0, 1.0, None)
    instance.enter_initialization_mode()
    instance.exit_initialization_mode()
    return instance


def references(instance, *names):
    by_name = {variable.name: vr for vr, variable in instance.vars.items()}
    return [by_name[name] for name in names]


def uncached(instance, vrs):
    return [instance._getters["Real"][vr]() for vr in vrs]


def test_repeated_reads_of_ports_follow_the_core_step_by_step():
    plant = slave()
    outputs = references(plant, "q_measured", "qd", "q")
    tau = references(plant, "tau")
    for k in range(20):
        plant.set_real(tau, [0.05 if k < 10 else -0.05])
        plant.do_step(k * 1e-3, 1e-3)
        values = plant.get_real(list(outputs))
        assert values == uncached(plant, outputs) == [plant.core.q_measured, plant.core.qd, plant.core.q]
        assert plant.get_real(list(tau)) == [plant.core.tau]
    assert plant.core.q != 0.0  # the plant moved, so the reads were of changing values
    assert tuple(outputs) in plant._port_readers and tuple(tau) in plant._port_readers


def test_parameters_and_mixed_tuples_read_the_same_values():
    controller = slave("FuzzyFrictionController")
    parameters = references(controller, "K", "rule_velocity[2]")
    mixed = references(controller, "tau", "K", "q")
    for _ in range(3):
        assert controller.get_real(list(parameters)) == [controller.core.parameters.K,
                                                         controller.core.parameters.rule_velocity[1]]
        assert controller.get_real(list(mixed)) == uncached(controller, mixed)
    assert not controller._port_readers  # a parameter in the tuple: never cached
    controller.set_real(references(controller, "K"), [123.0])
    assert controller.get_real(list(parameters))[0] == 123.0


def test_an_unknown_reference_still_names_itself_after_caching():
    reference = slave("ReferenceTrajectory")
    ports = references(reference, "q_ref", "qd_ref")
    assert reference.get_real(list(ports)) == reference.get_real(list(ports))
    with pytest.raises(TypeError, match="value reference 99999 is not a Real variable"):
        reference.get_real(ports + [99999])
    assert reference.get_real([]) == []
