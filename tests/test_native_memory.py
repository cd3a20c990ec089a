"""The native FMUs keep nothing per instance: 10 000 instantiate/free cycles of each leave the memory flat.

In fmpy (this process) and in the plain C host ``tests/c_host/script_host.c``;
``benchmarks/instance_memory.py --native`` prints the same figures, and a row
where each cycle loads and unloads the library as well.
"""
import shutil
import sys
from pathlib import Path

import pytest

from servo_cosim import build_fmus
from servo_cosim.fmu_src import FMUS
from script_host import compile_host

if not sys.platform.startswith("linux") or shutil.which("gcc") is None:
    pytest.skip("the native FMUs and the C host are built with gcc on linux64", allow_module_level=True)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
try:
    import instance_memory
finally:
    sys.path.pop(0)

CYCLES = 10_000
#: Most growth of the resident memory over CYCLES cycles [kB]: 10 B per cycle. One instance
#: (its struct, name and core) is well over 1 kB, so keeping any of it would show 100 times over.
GROWTH_KB = 100


@pytest.fixture(scope="module")
def native_fmus(tmp_path_factory):
    """name -> (model description, extracted folder) of each native FMU of dist/native/ (built when stale)."""
    from fmpy import extract, read_model_description

    dist = instance_memory.ensure_built(list(FMUS), native=True)
    root = tmp_path_factory.mktemp("native")
    return {name: (read_model_description(str(dist / f"{name}.fmu")),
                   Path(extract(str(dist / f"{name}.fmu"), str(root / name)))) for name in FMUS}


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return compile_host(tmp_path_factory.mktemp("script_host"))


@pytest.mark.parametrize("name", list(FMUS))
def test_ten_thousand_native_instances_keep_nothing_in_fmpy_nor_in_the_c_host(native_fmus, host, name):
    md, folder = native_fmus[name]
    assert md.generationTool == build_fmus.NATIVE_GENERATOR  # the C build, not the pythonfmu one
    start, end = instance_memory.fmpy_cycles(md, str(folder), 200, CYCLES)
    assert end - start < GROWTH_KB, (start, end)
    start, end = instance_memory.c_host_cycles(host, md, folder, 200, CYCLES)
    assert end - start < GROWTH_KB, (start, end)
    assert start < 8 * 1024  # the C host with a native FMU: a few MB, no Python interpreter in it
