"""The master's time bases: floating-point seconds, or libcosim's whole nanoseconds.

With ``clock = "seconds"`` the communication points are ``t_k = start + k h``
and every doStep gets the same ``h``; with ``clock = "nanoseconds"`` time is
an integer count of nanoseconds, as in libcosim (see
``docs/timing.md#clocks``).
"""
__all__ = ["CLOCKS", "whole_nanoseconds"]

#: The master's clocks: floating-point seconds, or libcosim's nanoseconds.
CLOCKS = ("seconds", "nanoseconds")


def whole_nanoseconds(seconds):
    """``seconds`` [s] as the whole number of nanoseconds libcosim's clock holds.

    libcosim converts a time to nanoseconds by truncating ``seconds * 1e9``
    and back by dividing by 1e9; a value survives that round trip only if it
    is a whole number of nanoseconds.

    Returns
    -------
    int
        Nanoseconds.

    Raises
    ------
    ValueError
        ``seconds`` is not a whole number of nanoseconds (the message names
        the nearest value that is).
    """
    nanoseconds = round(seconds * 1e9)
    if int(seconds * 1e9) != nanoseconds or nanoseconds / 1e9 != seconds:
        raise ValueError(f"{seconds!r} s is not a whole number of nanoseconds, which libcosim's clock "
                         f"needs (it would hold {int(seconds * 1e9)} ns); use e.g. {nanoseconds / 1e9!r}")
    return nanoseconds
