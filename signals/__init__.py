"""Signal sources of servo-cosim: recorded or planned signals played as outputs (standard library only).

The core of the ``TableSource`` FMU (``fmu_src/table_source_slave.py``), at the level of
the plant and the controller, beside them: it drives any input of a scenario, the load
torque of the plant, the controller's reference, the motor torque, and belongs to neither.

* :mod:`servo_cosim.signals.table`: the table file (CSV with ``name [unit]`` headers),
  read and checked, one line naming the row and column of a problem, and written;
* :mod:`servo_cosim.signals.interpolation`: hold, linear and monotone cubic
  (Fritsch-Carlson) interpolation with first and second derivatives, a registry;
* :mod:`servo_cosim.signals.source`: :class:`TableSource`, the player, with
  :class:`TableParameters` (interpolation, extrapolation).
"""
from .interpolation import METHODS
from .source import EXTRAPOLATIONS, TableParameters, TableSource, table_of
from .table import TIME_TOLERANCE, UNITS, Table, TableError, format_table, parse_table, read_table

__all__ = ["EXTRAPOLATIONS", "METHODS", "TIME_TOLERANCE", "UNITS", "Table", "TableError", "TableParameters",
           "TableSource", "format_table", "parse_table", "read_table", "table_of"]
