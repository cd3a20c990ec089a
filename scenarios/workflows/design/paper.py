"""The paper experiment with a given gain schedule: RMS errors of the fuzzy observer run."""
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.output.metrics import run_metrics
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.workflows.processes import ProcessDied, run_in_processes


# -- the paper experiment ----------------------------------------------------------------------

def paper_rms(parameter_values, schedules, stop=100.0, jobs=2, fmu_dir=None):
    """RMS tracking error of the paper's fuzzy-observer run for each gain schedule.

    Parameters
    ----------
    parameter_values : dict
        Controller parameters by FMI name (:func:`servo_cosim.controller.parameter_file.load_parameter_file`);
        the ``rule_gain`` entries are replaced by each schedule's.
    schedules : dict
        ``{label: gains}``.
    stop : float
        Length of the run [s] (the scenario's 100 s by default).
    jobs : int
        Parallel processes (:func:`servo_cosim.scenarios.workflows.processes.run_in_processes`).
    fmu_dir : str or pathlib.Path, optional
        Folder of ready-built FMUs (default ``dist/``, built when stale).

    Returns
    -------
    dict
        ``{label: {"rms_error", "max_error", "reversal_peak_error"}}`` [rad].
    """
    load_system(load("paper", stop=stop), fmu_dir=fmu_dir)  # build stale FMUs once, in this process
    base = {k: v for k, v in parameter_values.items() if not k.startswith("rule_gain[")}
    tasks = [(label, base, list(gains), stop, fmu_dir) for label, gains in schedules.items()]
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
    label, values, gains, stop, fmu_dir = task
    scenario = load("paper", stop=stop)
    parameters = scenario.components["controller"].parameters
    parameters.update(values)
    parameters.update({f"rule_gain[{i + 1}]": float(g) for i, g in enumerate(gains)})
    system = load_system(scenario, fmu_dir=fmu_dir, build=False)
    result = simulate(system, "fuzzy_observer")
    if result.status != "ok":
        raise RuntimeError(result.message)
    return label, run_metrics(result.signals, scenario.metrics)


def paper_eso_metrics(parameter_values, bandwidths, encoder_resolution, stop=100.0, jobs=2, velocity_source=3,
                      fmu_dir=None):
    """Tracking error and torque roughness of the paper's ``fuzzy_observer_eso`` run per bandwidth.

    The run takes its velocity from the disturbance observer (``velocity_source = 3``,
    the default) or the plant's velocity output (1), and the plant reads its position
    with an encoder of ``encoder_resolution`` [rad] (0: ideal).

    Parameters
    ----------
    parameter_values : dict
        Controller parameters by FMI name (the design's parameter file).
    bandwidths : sequence of float
        Observer bandwidths [rad/s].
    encoder_resolution : float
        Encoder count [rad].
    stop : float
        Length of the run [s].
    jobs : int
        Parallel processes.
    velocity_source : int
        3 (the observer's ``v_hat``) or 1 (the measured velocity).
    fmu_dir : str or pathlib.Path, optional
        Folder of ready-built FMUs (default ``dist/``, built when stale).

    Returns
    -------
    dict
        ``{bandwidth: {"rms_error", "max_error", "reversal_peak_error" [rad], "torque_roughness" [N.m]}}``,
        and under the key ``None`` the same for the paper's ``pd_only`` run with the
        same encoder, differentiating it (``velocity_source = 2``) when the observer
        runs on ``v_hat``, with the measured velocity otherwise.
    """
    load_system(load("paper", stop=stop), fmu_dir=fmu_dir)  # build stale FMUs once, in this process
    bandwidths = [None] + [float(b) for b in bandwidths]
    tasks = [(dict(parameter_values), b, float(encoder_resolution), stop, velocity_source, fmu_dir)
             for b in bandwidths]
    if jobs > 1 and len(tasks) > 1:
        results = run_in_processes(_eso_task, tasks, jobs)
    else:
        results = [_eso_task(task) for task in tasks]
    for bandwidth, result in zip(bandwidths, results):
        if isinstance(result, ProcessDied):
            raise RuntimeError(f"the run at bandwidth {bandwidth}: its process died twice (an FMU crashed the process)")
    return dict(zip(bandwidths, results))


def _eso_task(task):
    from servo_cosim.scenarios.language.scenario import VariableRef
    from servo_cosim.scenarios.workflows.cases import torque_roughness

    values, bandwidth, resolution, stop, source, fmu_dir = task
    scenario = load("paper", stop=stop)
    scenario.components["controller"].parameters.update(values)
    scenario.components["plant"].parameters["encoder_resolution"] = resolution
    if bandwidth is None:  # the PD loop, its velocity differentiated from the encoder
        run, scenario.settings = "pd_only", {"controller": {"velocity_source": 2 if source == 3 else 1}}
    else:
        run, scenario.settings = "fuzzy_observer_eso", {"controller": {"velocity_source": source,
                                                                       "disturbance_bandwidth": bandwidth}}
    scenario.record, scenario.decimation = [VariableRef("controller", "tau")], 1
    system = load_system(scenario, fmu_dir=fmu_dir, build=False)
    result = simulate(system, run)
    if result.status != "ok":
        raise RuntimeError(result.message)
    metrics = run_metrics(result.signals, scenario.metrics)
    tau = result.data[:result.steps_done + 1, result.columns.index("controller.tau")]
    metrics["torque_roughness"] = torque_roughness(tau, scenario.experiment.step)
    return metrics
