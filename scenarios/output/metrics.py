"""Tracking metrics of docs/method.md#metrics, computed at the full communication rate.

The error is the true tracking error ``e = q_ref - q`` of the reference and
the plant's true position (not the quantized measurement) at every
communication point of the run, not only at the recorded (decimated) rows.
"""
import numpy as np

from servo_cosim.scenarios.engine.master import Diverged

__all__ = ["tracking_error", "run_metrics", "improvement", "DivergenceWatch", "divergence", "run_mode"]


def tracking_error(signals):
    """``e = reference - position`` [rad] at every communication point.

    Parameters
    ----------
    signals : dict
        ``RunResult.signals``: numpy arrays ``"reference"`` and ``"position"``.

    Returns
    -------
    numpy.ndarray
    """
    return signals["reference"] - signals["position"]


def run_metrics(signals, spec):
    """RMS error, max error after the transient and peak error in the reversal windows.

    Parameters
    ----------
    signals : dict
        ``RunResult.signals``: ``"time"`` [s], ``"reference"`` [rad],
        ``"position"`` [rad], ``"reference_velocity"`` [rad/s].
    spec : servo_cosim.scenarios.language.scenario.MetricsSpec
        ``transient`` [s] is excluded from the max and reversal errors (the
        start-up transient, e.g. from an initial bristle deflection);
        ``reversal_velocity`` [rad/s]: the samples with ``|qd_ref|`` below
        it form the reversal windows.

    Returns
    -------
    dict
        ``rms_error``, ``max_error``, ``reversal_peak_error`` [rad]; None when
        the run has no sample (after the transient, or in a reversal window).
    """
    with np.errstate(over="ignore", invalid="ignore"):  # a run gone to inf/NaN: its metrics say so, no warning
        return _metrics(tracking_error(signals), signals, spec)


def _metrics(e, signals, spec):
    if e.size == 0:
        return {"rms_error": None, "max_error": None, "reversal_peak_error": None}
    after = signals["time"] >= signals["time"][0] + spec.transient
    reversal = after & (np.abs(signals["reference_velocity"]) < spec.reversal_velocity)
    peak = lambda mask: float(np.max(np.abs(e[mask]))) if mask.any() else None
    return {"rms_error": float(np.sqrt(np.mean(e * e))), "max_error": peak(after),
            "reversal_peak_error": peak(reversal)}


def improvement(baseline_rms, rms):
    """``RMS(baseline) / RMS(run)``; None when either is missing or the run's error is zero."""
    if baseline_rms is None or rms is None or rms == 0.0:
        return None
    return baseline_rms / rms


class DivergenceWatch:
    """Watches a run's tracking error, a block of steps at a time, for a loop that diverged.

    The bound is ``spec.diverged_error`` [rad], by default the larger of
    1 rad and 10 times the largest ``|reference|`` so far: far beyond any
    error of a loop that tracks, and reached by one that has gone unstable.
    A non-finite error is over any bound. Pass it to
    :meth:`servo_cosim.scenarios.engine.master.Master.run` as ``watch``: the run
    stops, and its record ends, at the first point whose error is beyond the bound.

    Parameters
    ----------
    spec : servo_cosim.scenarios.language.scenario.MetricsSpec
    """

    def __init__(self, spec):
        self.spec = spec
        self.largest_reference = 0.0  # [rad] so far

    def __call__(self, signals):
        """Why the error of these steps says the loop diverged, or None.

        Parameters
        ----------
        signals : dict
            ``"time"`` [s], ``"reference"`` and ``"position"`` [rad] of
            consecutive communication points (arrays of one length).

        Returns
        -------
        servo_cosim.scenarios.engine.master.Diverged or None
            Its message: one sentence, the error variable, how large it got,
            when, and the bound; its index: the first point beyond the bound.
        """
        e = tracking_error(signals)
        if e.size == 0:
            return None
        spec, key = self.spec, "metrics.diverged_error"
        if spec.diverged_error is not None:
            bound = np.full(e.size, spec.diverged_error)
        else:
            reference = np.abs(signals["reference"])
            reference = np.where(np.isfinite(reference), reference, 0.0)
            so_far = np.maximum.accumulate(np.maximum(reference, self.largest_reference))
            self.largest_reference = float(so_far[-1])
            bound = np.maximum(1.0, 10.0 * so_far)
            key += " (default)"
        with np.errstate(invalid="ignore"):
            size = np.where(np.isfinite(e), np.abs(e), np.inf)
        beyond = size > bound
        if not beyond.any():
            return None
        first = int(np.argmax(beyond))
        return Diverged(f"the tracking error reached {size[first]:.3g} rad at t = {signals['time'][first]:.6g} s, "
                        f"beyond {key} = {bound[first]:.3g} rad (error {spec.reference} - {spec.position}): the loop "
                        f"diverged (a step too long for the gains?)", first)


def divergence(signals, spec):
    """Why a whole run's tracking error says its loop diverged, or None (see :class:`DivergenceWatch`)."""
    found = DivergenceWatch(spec)(signals)
    return found.message if found else None


def run_mode(system, run):
    """The value of the scenario's ``metrics.mode`` parameter in ``run`` (None when not declared)."""
    metrics = system.scenario.metrics
    if metrics is None or metrics.mode is None:
        return None
    return system.value(run, metrics.mode)


