"""Is a scenario's duration a whole number of periods of its periodic references?

The tracking metrics of a periodic reference depend on which part of its
period a run covers: eq. 13 (``ReferenceTrajectory`` profile 1) has its slow,
low-amplitude parts near 0, N/(2f) and N/f, so a run cut at 40 s of a 100 s
envelope overstates the gain of a friction compensator. :func:`period_warning`
says so before a run starts.
"""
from .scenario import VariableRef

__all__ = ["reference_period", "period_warning"]

_TOLERANCE = 1e-9


def reference_period(system, run, component):
    """The period [s] of a ``ReferenceTrajectory`` component's outputs in ``run``; None when not periodic.

    Profile 1 (eq. 13): ``N / f`` for a whole ``N = envelope_ratio``; profile
    2 (sine): ``1 / f``; profile 4 (torque triangle): ``torque_period``.
    """
    value = lambda name: system.value(run, VariableRef(component, name))
    profile = value("profile")
    if profile == 1:
        ratio, frequency = value("envelope_ratio"), value("frequency")
        if not frequency or abs(ratio - round(ratio)) > _TOLERANCE * max(1.0, abs(ratio)) or round(ratio) == 0:
            return None
        return abs(round(ratio) / frequency)
    if profile == 2:
        return abs(1.0 / value("frequency")) if value("frequency") else None
    if profile == 4:
        return value("torque_period") or None
    return None


def period_warning(system, run):
    """A warning (one line) when the run's duration is not a whole number of a reference's periods, else None."""
    length = system.experiment.stop - system.experiment.start
    for name, component in system.components.items():
        if component.model_identifier != "ReferenceTrajectory":
            continue
        period = reference_period(system, run, name)
        if period is None:
            continue
        periods = length / period
        if round(periods) == 0 or abs(periods - round(periods)) > 1e-6 * max(1.0, periods):
            return (f"{length:g} s is {periods:.4g} periods of '{name}' (period {period:g} s); "
                    f"metrics over a part of a period depend on which part: use a whole number of periods")
    return None
