"""A short run of the C-host fuzz (tests/fmi_fuzz.py; the full run: ``python tests/fmi_fuzz.py``).

Random call sequences, resource locations and damaged states through a
plain C host: no signal, no fmi2Fatal, every fmi2Error with a message.
"""
import shutil
import sys

import pytest

import fmi_fuzz

if not sys.platform.startswith("linux") or shutil.which("gcc") is None:
    pytest.skip("the native layer and the C host need linux64 and gcc", allow_module_level=True)


def test_random_calls_through_a_c_host_never_crash_nor_end_fatal(extracted_fmus):
    tally = fmi_fuzz.fuzz(400, seed=14, batch=200, report=lambda line: None)
    assert tally.cases == 400 and tally.calls > 4000
    assert tally.signals == [] and tally.fatal == [] and tally.silent_errors == []
    assert tally.statuses.get("OK", 0) > 1000  # the cases reach the stepping states, not only refusals
