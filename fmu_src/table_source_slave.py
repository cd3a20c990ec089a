"""FMU ``TableSource``: the columns of the table it carries (``resources/table.csv``) as outputs.

The parameters are the fields of :class:`signals.TableParameters`. Every column ``c`` of
the table is three outputs: ``c``, ``c_der`` and ``c_der2`` (its first and second time
derivatives). After ``doStep(t, h)`` the outputs belong to ``t + h``. Each table is its own
build of this FMU (``build_fmus.build_table``): its variables are the table's columns.
"""
import os

from pythonfmu.default_experiment import DefaultExperiment

from core_slave import CoreSlave
from servo_cosim.signals import TableParameters
from servo_cosim.signals import TableSource as PlayerCore
from servo_cosim.signals import table_of


class TableSource(CoreSlave):
    """Plays a table: hold, linear or monotone cubic interpolation, with derivative outputs."""

    core_class = PlayerCore  # bound to the table of this FMU's resources in __init__ (see for_table)
    parameters_class = TableParameters
    description = "Table source: the columns of a table file as outputs, interpolated, with their derivatives"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
    table_file = "table.csv"  # in the FMU's resources/, where the build puts the table

    def __init__(self, **kwargs):
        if self.core_class.TABLE is None:  # the class as pythonfmu finds it: read the table it carries
            with open(os.path.join(kwargs["resources"], self.table_file), encoding="utf-8", newline="") as stream:
                self.core_class = PlayerCore.playing(table_of(stream.read()))
        super().__init__(**kwargs)

    @classmethod
    def for_table(cls, text):
        """This slave class bound to the table file's text ``text`` (what the build reads its variables from)."""
        return type(cls.__name__, (cls,), {"core_class": PlayerCore.playing(table_of(text)),
                                           "__module__": cls.__module__, "__doc__": cls.__doc__})

    def _start_core(self):
        # The table's time is absolute: start where the experiment starts.
        self.core.reset(self.start_time)
