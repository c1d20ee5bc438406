import atexit
import os
import shutil
import tempfile

# Build outputs (FMUs, the co-simulation kernel) go to a cache of this session, never to the
# user's cache; subprocesses (`tics ...`) inherit it. See toolbox/resources/__init__.py.
# One cache for the whole run: pytest-xdist's workers inherit the folder the controlling
# process made (the cache's writes are atomic renames of complete files, and a file that
# does not match its recorded hash is rebuilt, so two workers may build into it at once),
# and each FMU, kernel and compiled function is built once, not once per worker.
_CACHE = os.environ.get("TICS_TEST_CACHE_DIR")
if _CACHE is None:
    _CACHE = tempfile.mkdtemp(prefix="tics-test-cache-")
    os.environ["TICS_TEST_CACHE_DIR"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, True)
os.environ["TICS_CACHE_DIR"] = _CACHE

import matplotlib  # noqa: E402

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings

# Property tests draw the same examples on every run: CI results are reproducible.
settings.register_profile("tics", derandomize=True, print_blob=True)
settings.load_profile("tics")


# The longest test files first (measured: `pytest --durations`): pytest-xdist's loadfile
# scheduling hands out files in collection order, so a long file collected last would leave
# one worker alone at the end.
_LONGEST_FIRST = ("test_report_browser.py", "test_diagnose_fmus.py", "test_cosim_noise.py",
                  "test_wheel_install.py", "test_diagnose_outputs.py", "test_cosim_cli.py",
                  "test_diagnose_real.py", "test_synthesis_coupling.py", "test_docs_guide.py",
                  "test_diagnose_compound.py", "test_sweep_run.py", "test_diagnose_effects.py")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(_LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
