"""A short run of the C-host fuzz (tests/fmi_fuzz.py; the full run: ``python tests/fmi_fuzz.py``).

Random call sequences, resource locations and damaged states through a
plain C host: no signal, no fmi2Fatal, every fmi2Error with a message.
"""
import shutil
import sys
from pathlib import Path

import pytest

import fmi_fuzz

if not sys.platform.startswith("linux") or shutil.which("gcc") is None:
    pytest.skip("the native layer and the C host need linux64 and gcc", allow_module_level=True)


def test_random_calls_through_a_c_host_never_crash_nor_end_fatal(extracted_fmus):
    tally = fmi_fuzz.fuzz(400, seed=14, batch=200, report=lambda line: None)
    assert tally.cases == 400 and tally.calls > 4000
    assert tally.signals == [] and tally.fatal == [] and tally.silent_errors == []
    assert tally.statuses.get("OK", 0) > 1000  # the cases reach the stepping states, not only refusals


# -- threads: different FMUs starting at the same moment -----------------------------------------------
@pytest.fixture(scope="module")
def prepared(extracted_fmus, tmp_path_factory):
    """(host, targets): the script host and the three FMUs extracted, with sample states."""
    host, targets, _ = fmi_fuzz.prepare(tmp_path_factory.mktemp("threads"))
    return host, targets


def test_three_fmus_cold_started_on_three_threads_never_crash(prepared):
    host, targets = prepared
    failures, first = fmi_fuzz.cold_start_failures(host, targets, 15, threads=3)
    assert failures == 0, first


def test_random_calls_on_threads_from_a_cold_start_never_crash_nor_end_fatal(extracted_fmus):
    tally = fmi_fuzz.fuzz_threads(8, threads=3, cases=6, seed=27)
    assert tally.cases == 8 * 3 * 6 and tally.calls > 8 * 3 * 6 * 5
    assert tally.signals == [] and tally.fatal == [] and tally.silent_errors == []
    assert tally.statuses.get("OK", 0) > 100


def python_of_this_process():
    """(libpython path, home) of the CPython running the tests."""
    import sysconfig
    folder, name = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    library = Path(folder, name)
    if not library.is_file():
        pytest.skip(f"this CPython has no shared {name} in {folder}")
    return library, sys.base_prefix


def test_threads_cold_start_in_a_c_host_that_started_python_itself(prepared):
    host, targets = prepared
    library, home = python_of_this_process()
    failures, first = fmi_fuzz.cold_start_failures(host, targets, 8, threads=3,
                                                   before=[f"libpython {library}", f"pystart {home}"])
    assert failures == 0, first


def test_threads_cold_start_after_a_plain_pythonfmu_fmu_started_python(prepared, toy_fmus, tmp_path):
    from fmpy import extract, read_model_description
    host, targets = prepared
    library, _ = python_of_this_process()
    toy = extract(str(toy_fmus["ToyClock"]), str(tmp_path / "toy"))
    md = read_model_description(toy)
    before = [f"libpython {library}", f"load ToyClock {toy}", f"new toy {md.guid} {Path(toy, 'resources').as_uri()}"]
    failures, first = fmi_fuzz.cold_start_failures(host, targets, 8, threads=3, before=before)
    assert failures == 0, first


FMPY_THREADS = '''
import json, sys, threading
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
folders = json.loads(sys.argv[1])
start = threading.Barrier(len(folders))
outcomes = {}
# read here, not on the threads: lxml's schema parsing (fmpy validates the model description) is
# not thread-safe, and the test is about the FMUs' start-up, not the host's XML
guids = {name: read_model_description(folder).guid for name, folder in folders.items()}

def run(name, folder):
    slave = FMU2Slave(guid=guids[name], unzipDirectory=folder, modelIdentifier=name, instanceName=name)
    start.wait()
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    for k in range(5):
        slave.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
    slave.terminate()
    slave.freeInstance()
    outcomes[name] = "ok"

threads = [threading.Thread(target=run, args=item) for item in folders.items()]
for thread in threads:
    thread.start()
for thread in threads:
    thread.join()
print(json.dumps(outcomes))
'''


def test_threads_cold_start_in_fmpy(extracted_fmus, tmp_path):
    import json
    import subprocess
    folders = {name: str(folder) for name, (_, folder) in extracted_fmus.items()}
    for _ in range(3):
        result = subprocess.run([sys.executable, "-c", FMPY_THREADS, json.dumps(folders)], capture_output=True,
                                text=True, timeout=300, cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-3000:]
        assert json.loads(result.stdout.strip().splitlines()[-1]) == {name: "ok" for name in folders}, \
            result.stderr[-3000:]
