"""Tracking metrics of docs/method.md#metrics, computed at the full communication rate.

The error is the true tracking error ``e = q_ref - q`` of the reference and
the plant's true position (not the quantized measurement) at every
communication point of the run, not only at the recorded (decimated) rows.
"""
import numpy as np

__all__ = ["tracking_error", "run_metrics", "improvement", "divergence", "run_mode"]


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


def divergence(signals, spec):
    """Why a run's tracking error says its loop diverged, or None.

    The bound is ``spec.diverged_error`` [rad], by default the larger of
    1 rad and 10 times the largest ``|reference|``: far beyond any error of
    a loop that tracks, and reached by one that has gone unstable. A
    non-finite error is over any bound.

    Returns
    -------
    str or None
        One sentence: the largest error, when, and the bound.
    """
    e = tracking_error(signals)
    if e.size == 0:
        return None
    bound = spec.diverged_error
    key = "metrics.diverged_error"
    if bound is None:
        reference = signals["reference"][np.isfinite(signals["reference"])]
        bound = max(1.0, 10.0 * float(np.max(np.abs(reference)))) if reference.size else 1.0
        key += " (default)"
    size = np.where(np.isfinite(e), np.abs(e), np.inf)
    if not np.any(size > bound):
        return None
    first = int(np.argmax(size > bound))
    return (f"the tracking error reached {size[first]:.3g} rad at t = {signals['time'][first]:.6g} s, beyond "
            f"{key} = {bound:.3g} rad: the loop diverged (a step too long for the gains?)")
def run_mode(system, run):
    """The value of the scenario's ``metrics.mode`` parameter in ``run`` (None when not declared)."""
    metrics = system.scenario.metrics
    if metrics is None or metrics.mode is None:
        return None
    return system.value(run, metrics.mode)


