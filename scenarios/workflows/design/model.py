"""The design's inputs: its settings, and the local friction model read from a parameter file."""
from dataclasses import dataclass, fields

import numpy as np

from servo_cosim.controller.parameter_file import CONTROLLER_TABLE, read_parameter_file
from servo_cosim.controller.parameters import MAX_RULES, ControllerParameters


#: The paper's Appendix A column "K_i" (its observer gains l_i, "-l r" sign) at
#: its rule velocities; as injection gains of the sign of docs/method.md#observer-and-control, ``L_i = -l_i``.
PAPER_SIGN_GAIN = (0.0, 0.1, 0.05, 0.01, 0.05, 0.1, 0.0)

CRITERIA = ("max-gain", "max-damping")
#: The most check-grid points per rule interval: a million (the grid of every interval is held in memory).
MAX_POINTS = 10**6


@dataclass
class DesignSettings:
    """Criteria of the gain design (docs/method.md#choosing-the-gains).

    Attributes
    ----------
    min_damping : float
        Smallest admissible damping ``-Re(s)/|s|`` of any error pole [1].
    min_rate : float
        Smallest admissible decay rate of the slowest error pole [1/s].
    sample_period : float
        Controller sample period ``h`` [s].
    bandwidth : float
        Bound on ``|s| h`` of the two slowest error poles [1].
    max_gain : float
        Largest gain the chooser considers [1].
    points_per_interval : int
        Velocity grid points per rule interval, end points included.
    criterion : str
        ``"max-gain"`` or ``"max-damping"``.
    """

    min_damping: float = 0.6
    min_rate: float = 10.0
    sample_period: float = 1e-3
    bandwidth: float = 0.5
    max_gain: float = 100.0
    points_per_interval: int = 2000
    criterion: str = "max-gain"

    @property
    def max_modulus(self):
        """Bound on the modulus of the two slowest poles [rad/s]."""
        return self.bandwidth / self.sample_period

    def check(self):
        """Raise ValueError naming the first setting out of range."""
        if not 0.0 <= self.min_damping < 1.0:
            raise ValueError(f"min_damping = {self.min_damping!r}: expected 0 <= value < 1")
        for name in ("min_rate", "sample_period", "bandwidth", "max_gain"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected > 0")
        if not 2 <= self.points_per_interval <= MAX_POINTS:  # beyond, the check grid outgrows the memory
            raise ValueError(f"points_per_interval = {self.points_per_interval!r}: expected 2..{MAX_POINTS}")
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion = {self.criterion!r}: expected one of {', '.join(CRITERIA)}")


# -- the model ---------------------------------------------------------------------------------

def model_from_file(path):
    """Controller parameters from a parameter file's ``[controller]`` table.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    parameters : ControllerParameters
        Defaults for what the file does not set; arrays padded to 15 entries.
    has_gains : bool
        The file sets ``rule_gain`` (a given schedule).

    Raises
    ------
    ValueError
        Unreadable file, unknown key, or invalid parameters.
    """
    table = read_parameter_file(path)[CONTROLLER_TABLE]
    p = ControllerParameters()
    names = {f.name.rstrip("_"): f.name for f in fields(p)}
    for key, value in table.items():
        if key not in names:
            raise ValueError(f"{path}: [{CONTROLLER_TABLE}] has an unknown parameter '{key}'")
        if isinstance(value, list):
            if len(value) > MAX_RULES:
                raise ValueError(f"{path}: [{CONTROLLER_TABLE}] {key} has {len(value)} entries; at most {MAX_RULES}")
            current = list(getattr(p, names[key]))
            current[:len(value)] = [float(x) for x in value]
            value = current
        setattr(p, names[key], value)
    n = int(p.n_rules)
    if "rule_gain" not in table:
        p.rule_gain = [0.0] * MAX_RULES
    for name in ("rule_velocity", "rule_alpha", "rule_gain"):
        if name in table and len(table[name]) < n:
            raise ValueError(f"{path}: [{CONTROLLER_TABLE}] {name} has {len(table[name])} entries; "
                             f"n_rules = {n} needs {n}")
    try:
        p.validate()
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    return p, "rule_gain" in table


def rule_points(p):
    """``(rule velocities [rad/s], rule poles alpha_i [1/s])`` of a model, as arrays of its ``n_rules``."""
    n = int(p.n_rules)
    return np.array(p.rule_velocity[:n], float), np.array(p.rule_alpha[:n], float)
