"""The paper experiment with a given gain schedule: RMS errors of the fuzzy observer run."""
from scenarios.engine.fmus import load_system
from scenarios.engine.master import simulate
from scenarios.output.metrics import run_metrics
from scenarios.spec.scenario import load
from scenarios.workflows.processes import ProcessDied, run_in_processes


# -- the paper experiment ----------------------------------------------------------------------

def paper_rms(parameter_values, schedules, stop=100.0, jobs=2):
    """RMS tracking error of the paper's fuzzy-observer run for each gain schedule.

    Parameters
    ----------
    parameter_values : dict
        Controller parameters by FMI name (:func:`controller.parameter_file.load_parameter_file`);
        the ``rule_gain`` entries are replaced by each schedule's.
    schedules : dict
        ``{label: gains}``.
    stop : float
        Length of the run [s] (the scenario's 100 s by default).
    jobs : int
        Parallel processes (:func:`scenarios.workflows.processes.run_in_processes`).

    Returns
    -------
    dict
        ``{label: {"rms_error", "max_error", "reversal_peak_error"}}`` [rad].
    """
    load_system(load("paper", stop=stop))  # build stale FMUs once, in this process
    base = {k: v for k, v in parameter_values.items() if not k.startswith("rule_gain[")}
    tasks = [(label, base, list(gains), stop) for label, gains in schedules.items()]
    if jobs > 1 and len(tasks) > 1:
        results = run_in_processes(_paper_task, tasks, jobs)
    else:
        results = [_paper_task(task) for task in tasks]
    for (label, *_), result in zip(tasks, results):
        if isinstance(result, ProcessDied):
            raise RuntimeError(f"the paper run of the schedule {label!r}: its process died twice (an FMU "
                               f"crashed the process)")
    return dict(results)


def _paper_task(task):
    label, values, gains, stop = task
    scenario = load("paper", stop=stop)
    parameters = scenario.components["controller"].parameters
    parameters.update(values)
    parameters.update({f"rule_gain[{i + 1}]": float(g) for i, g in enumerate(gains)})
    system = load_system(scenario, build=False)
    result = simulate(system, "fuzzy_observer")
    if result.status != "ok":
        raise RuntimeError(result.message)
    return label, run_metrics(result.signals, scenario.metrics)
