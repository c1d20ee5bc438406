"""Shared helpers of the tests/test_fmu_*.py files: one build of every FMU per session and
three independent ways to run them (fmpy's FMU2Slave/FMU3Slave loop, fmpy.simulate_fmu,
libcosim)."""

import atexit
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from toolbox.fmi.build import build_fmu, default_fmu_dir, fmu_filename
from toolbox.fmi.interface import load_interface
from toolbox.fmi.loader import instantiate, read_model_description

#: the models exchanged with other tools (the other models of fmus/ are tested with the code
#: that uses them)
MODELS = ("encoder", "linear_encoder", "joint_plant", "phantom_plant")

_ROOT = Path(tempfile.mkdtemp(prefix="tics-fmu-tests-"))
atexit.register(shutil.rmtree, _ROOT, True)


@lru_cache(maxsize=None)
def fmu_dir(fmi):
    """Folder with :data:`MODELS` built for FMI ``fmi`` (built once per test session)."""
    from concurrent.futures import ThreadPoolExecutor

    # the test run's build cache (tests/conftest.py): built once for both workers
    out = default_fmu_dir()
    with ThreadPoolExecutor(max_workers=2) as pool:   # gcc runs in subprocesses
        list(pool.map(lambda m: build_fmu(m, fmi, out), MODELS))
    return out


def fmu_path(model, fmi="2"):
    return fmu_dir(fmi) / fmu_filename(model, fmi)


@lru_cache(maxsize=None)
def unzipped(model, fmi="2"):
    import fmpy

    return fmpy.extract(str(fmu_path(model, fmi)), unzipdir=str(_ROOT / f"x-{model}-{fmi}"))


class Logged:
    """Collects the messages an FMU logs."""

    def __init__(self):
        self.messages = []

    def __call__(self, status, category, message):
        self.messages.append((status, category, message))

    def text(self):
        return " | ".join(m for _, _, m in self.messages)


def slave(model, fmi="2", name="instance", logger=None):
    return instantiate(fmu_path(model, fmi), name, logger=logger, unzipdir=unzipped(model, fmi))


def _setters(fmu, fmi):
    if fmi == "2":
        return fmu.setReal, fmu.setInteger, fmu.getReal, fmu.getInteger
    return fmu.setFloat64, fmu.setInt32, fmu.getFloat64, fmu.getInt32


def set_values(fmu, fmi, iface, values):
    set_r, set_i, _, _ = _setters(fmu, fmi)
    for name, value in values.items():
        fv = iface.variable(name)
        if fv.type == "Integer":
            set_i([fv.vr], [int(value)])
        else:
            set_r([fv.vr], [float(value)])


def get_outputs(fmu, fmi, iface):
    _, _, get_r, get_i = _setters(fmu, fmi)
    out = []
    for fv in iface.by_causality("output"):
        out.append(get_i([fv.vr])[0] if fv.type == "Integer" else get_r([fv.vr])[0])
    return out


def run_slave(model, inputs, h, parameters=None, fmi="2"):
    """The straightforward master: at each t_k set u_k, read y_k, then doStep.

    Returns
    -------
    numpy.ndarray, shape (n, n_outputs): y_k = h(x_k, u_k), no recording delay.
    """
    iface = load_interface(model)
    fmu = slave(model, fmi)
    names = [v.name for v in iface.by_causality("input")]
    inputs = np.atleast_2d(inputs)
    if fmi == "2":
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    else:
        fmu.enterInitializationMode(startTime=0.0)
    set_values(fmu, fmi, iface, parameters or {})
    set_values(fmu, fmi, iface, dict(zip(names, inputs[0])))
    fmu.exitInitializationMode()
    out = []
    for k, u in enumerate(inputs):
        set_values(fmu, fmi, iface, dict(zip(names, u)))
        out.append(get_outputs(fmu, fmi, iface))
        if k < len(inputs) - 1:
            fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    fmu.terminate()
    fmu.freeInstance()
    return np.array(out, dtype=float)


def run_simulate_fmu(model, inputs, h, parameters=None, fmi="2"):
    """fmpy.simulate_fmu with the inputs given at t_k = k h (outputs in spec order)."""
    import fmpy

    iface = load_interface(model)
    inputs = np.atleast_2d(inputs)
    n = len(inputs)
    t = np.arange(n) * h
    dtype = [("time", float)] + [(v.name, float) for v in iface.by_causality("input")]
    signal = np.array([tuple([ti, *u]) for ti, u in zip(t, inputs)], dtype=dtype)
    outputs = [v.name for v in iface.by_causality("output")]
    res = fmpy.simulate_fmu(str(fmu_path(model, fmi)), start_time=0.0, stop_time=(n - 1) * h,
                            step_size=h, output_interval=h, input=signal,
                            start_values=dict(parameters or {}), output=outputs,
                            )
    return np.column_stack([res[name] for name in outputs]).astype(float)


def run_libcosim(model, inputs, h, parameters=None):
    """libcosim with the inputs overridden before each step (outputs in spec order)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    iface = load_interface(model)
    inputs = np.atleast_2d(inputs)
    n = len(inputs)
    execution = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    local = CosimLocalSlave(fmu_path=str(fmu_path(model, "2")), instance_name="s")
    assert local.ptr(), "libcosim could not load the FMU"
    index = execution.add_local_slave(local)
    for name, value in (parameters or {}).items():
        fv = iface.variable(name)
        if fv.type == "Integer":
            execution.integer_initial_value(index, fv.vr, int(value))
        else:
            execution.real_initial_value(index, fv.vr, float(value))
    in_vrs = [v.vr for v in iface.by_causality("input")]
    for vr, value in zip(in_vrs, inputs[0]):
        execution.real_initial_value(index, vr, float(value))
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator)
    observer = CosimObserver.create_time_series(buffer_size=n + 10)
    execution.add_observer(observer)
    outs = iface.by_causality("output")
    for fv in outs:
        kind = CosimVariableType.INTEGER if fv.type == "Integer" else CosimVariableType.REAL
        observer.start_time_series(index, value_reference=fv.vr, variable_type=kind)
    for k in range(n - 1):
        manipulator.slave_real_values(index, in_vrs, [float(x) for x in inputs[k]])
        execution.step(step_count=1)
    cols = []
    for fv in outs:
        get = (observer.time_series_integer_samples if fv.type == "Integer"
               else observer.time_series_real_samples)
        _, steps, values = get(index, fv.vr, from_step=0, sample_count=n + 5)
        cols.append(values)
    m = min(len(c) for c in cols)
    return np.column_stack([c[:m] for c in cols]).astype(float)


def model_description(model, fmi="2"):
    return read_model_description(fmu_path(model, fmi))
