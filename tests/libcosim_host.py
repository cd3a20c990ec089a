"""Run an SSP package in libcosim (libcosimpy) and write the observed samples as JSON.

Usage::

    python tests/libcosim_host.py PACKAGE.ssp N_STEPS OUT.json COMPONENT.VARIABLE [...]

``tests/test_ssp.py`` runs this in a separate process so that the exit status
tells whether libcosim and the Python FMUs it hosts shut down cleanly. The
execution uses the package's own algorithm (its ``osp:FixedStepAlgorithm``),
steps ``N_STEPS`` times and reads each Real variable at every step, step 0
(after initialization) included. OUT.json holds ``step`` (step numbers),
``time_ns`` (libcosim's time points, integer nanoseconds) and ``values``
(variable -> list of floats).
"""
import gc
import json
import sys

from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver


def samples(observer, index, reference, n_steps):
    """``(time_ns, steps, values)`` of one variable for steps 0 .. n_steps.

    libcosimpy 0.0.6 trims a read by the number of zero step numbers it
    returns, which drops one sample whenever step 0 is in it; step 0 is read
    on its own (a read of two samples that keeps the first).
    """
    t0, k0, v0 = observer.time_series_real_samples(index, reference, from_step=0, sample_count=2)
    t, k, v = observer.time_series_real_samples(index, reference, from_step=1, sample_count=n_steps)
    return list(t0[:1]) + list(t), list(k0[:1]) + list(k), list(v0[:1]) + list(v)


def main(package, n_steps, out, names):
    log_output_level(CosimLogLevel.WARNING)  # libcosim logs a parameter it could not set as a warning
    execution = CosimExecution.from_ssp_file(package)
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    assert execution.add_observer(observer)
    watched = []
    for name in names:
        component, variable = name.split(".", 1)
        index = execution.slave_index_from_instance_name(component)
        assert index is not None, f"no component {component} in {package}"
        references = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
        assert observer.start_time_series(index, references[variable], CosimVariableType.REAL)
        watched.append((name, index, references[variable]))
    assert execution.step(n_steps), execution.status()
    result = {"values": {}}
    for name, index, reference in watched:
        result["time_ns"], result["step"], result["values"][name] = samples(observer, index, reference, n_steps)
    # libcosim frees the FMU instances (which run Python) when the execution is destroyed:
    # do it now, while the interpreter is fully alive, not at exit.
    del execution
    del observer
    gc.collect()
    with open(out, "w", encoding="utf-8") as stream:
        json.dump(result, stream)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4:])
