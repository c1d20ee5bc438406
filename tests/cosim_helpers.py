"""Shared helpers of tests/test_cosim_*.py: the FMUs of the co-simulation, built once per
test run into the run's build cache (tests/conftest.py)."""

from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

from toolbox.systems.teleop import MODELS
from toolbox.fmi.build import build_fmu, default_fmu_dir


@lru_cache(maxsize=None)
def fmu_dir():
    """Folder holding the teleoperation FMUs (the test run's cache, shared by the workers;
    gcc in 2 processes for what is not built yet)."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(lambda m: build_fmu(m, "2"), MODELS + ("sine_source3",)))
    return default_fmu_dir()


@lru_cache(maxsize=None)
def design(name):
    from toolbox.design import load_design

    return load_design(name)
