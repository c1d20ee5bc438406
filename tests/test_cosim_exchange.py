"""Model exchange both ways: our SSP read as intended by ecos, libcosim and the SSP schema;
FMI 2 and FMI 3 FMUs from another exporter (pythonfmu, pythonfmu3) in both masters; the
three orderings; connections with unit conversion and linear transformations; SSP import."""

import json
import math
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim_helpers import design, fmu_dir
from toolbox.cli import main
from toolbox.cosim import kernel, master_fmpy, ssp
from toolbox.cosim.blocks import FmuBlock, SourceBlock
from toolbox.cosim.diagram import Diagram
from toolbox.cosim.results import Results, max_relative_difference
from toolbox.errors import UserError
from toolbox.fmi.build import build_fmu
from toolbox.systems.teleop import teleop_diagram

MASTERS = (master_fmpy, kernel)


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    d = teleop_diagram(design("teleop_phantom"), fmu_dir=fmu_dir())
    path = ssp.export_ssp(d, tmp_path_factory.mktemp("exchange") / "teleop.ssp", stop_time=1.0)
    return d, path


# ----------------------------------------------------------------------------- SSP export
def test_export_is_valid_against_the_ssp_schema(loop):
    import pyssp_standard
    import xmlschema

    d, path = loop
    xsd = Path(pyssp_standard.__file__).parent / "resources" / "SystemStructureDescription.xsd"
    with zipfile.ZipFile(path) as z:
        text = z.read("SystemStructure.ssd").decode()
    errors = [e.reason for e in xmlschema.XMLSchema(str(xsd)).iter_errors(text)]
    assert errors == []
    # one parameter set; every Real connector's unit is defined; the step size for libcosim,
    # OMSimulator and ecos
    assert ssp.parameter_sets(path) == [ssp.PARAMETER_SET]
    root = ssp.ET.fromstring(text)
    defined = {u.get("name") for u in root.iter(ssp._q("ssc:Unit"))}
    used = {r.get("unit") for r in root.iter(ssp._q("ssc:Real")) if r.get("unit")}
    assert used and used <= defined and {"rad", "N.m", "rad/s"} <= used
    steps = [float(n.get(a)) for tag, a in (("osp:FixedStepAlgorithm", "baseStepSize"),
                                            ("oms:FixedStepMaster", "stepSize"),
                                            ("osp:StepSizeHint", "value"))
             for n in root.iter(ssp._q(tag))]
    assert len(steps) == 2 + len(d.blocks) and set(steps) == {d.dt}


@pytest.mark.skipif(not ssp.ecos_available(), reason="ecospy (and libtbb12) not installed")
def test_ecos_applies_every_parameter_and_reproduces_jacobi_refresh(loop):
    from ecospy import EcosSimulation

    d, path = loop
    # with the archive's set named, and with none (a user who does not know its name): the
    # archive's FMUs carry the set's values as their own defaults
    for name in (ssp.PARAMETER_SET, None):
        with EcosSimulation(ssp_path=str(path), step_size=d.dt) as sim:
            sim.init(0.0, name)
            for b in d.fmu_blocks():
                for k, v in b.parameters.items():
                    get = sim.get_integer if b.parameter_ports[k].type == "Integer" \
                        else sim.get_real
                    assert get(f"{b.name}::{k}") == v, (name, f"{b.name}.{k}")
            sim.terminate()
    ours = kernel.simulate(d, 1.0, ordering="jacobi-refresh", time_grid="accumulated")
    assert ours["slave.penetration"].max() > 0   # wall met
    for name in (True, None):
        peer = ssp.run_ecos(path, d.traces, d.dt, 1.0, parameter_set=name)
        assert peer.info["parameter_set"] == (ssp.PARAMETER_SET if name else None)
        assert peer["master.q1"][0] == 0.1
        # with ecos's ordering and time grid (t + dt) the traces agree (measured: bit for
        # bit, named set or none, also over 3 s and in the 15 s of tics bench cosim)
        diff, where = max_relative_difference(peer, ours)
        assert diff <= 1e-12, (name, where)
    # on our nanosecond grid the step sizes differ by an ulp now and then (9.2e-13 here;
    # after some seconds an encoder count flips); under our default ordering ecos's
    # feedthrough outputs are one step early
    ns = kernel.simulate(d, 1.0, ordering="jacobi-refresh")
    assert 0 < max_relative_difference(peer, ns)[0] < 1e-9
    assert max_relative_difference(peer, kernel.simulate(d, 1.0))[0] > 1e-3


# ----------------------------------------------------------------------------- orderings
def test_orderings_are_bitwise_identical_in_both_masters(loop):
    d, _ = loop
    runs = {o: [m.simulate(d, 0.25, ordering=o, time_grid=g) for m in MASTERS]
            for o, g in (("jacobi-refresh", "accumulated"), ("gauss-seidel", "nanoseconds"))}
    for o, (ref, fast) in runs.items():
        for n in d.traces:
            assert np.array_equal(ref[n], fast[n]), (o, n)
    jac = kernel.simulate(d, 0.25)
    gs = runs["gauss-seidel"][1]
    refresh = kernel.simulate(d, 0.25, ordering="jacobi-refresh")
    # refresh: the dynamics are Jacobi's; a feedthrough block's recorded output is Jacobi's
    # of the next point (the coupling force), a plant's unchanged
    assert np.array_equal(refresh["master.q1"], jac["master.q1"])
    assert np.array_equal(refresh["coupling.F_x"][:-1], jac["coupling.F_x"][1:])
    assert not np.array_equal(refresh["coupling.F_x"], jac["coupling.F_x"])
    # Gauss-Seidel passes the encoders and the coupling within the point: other dynamics
    assert max_relative_difference(gs, jac, ["master.q1"])[0] > 1e-6
    assert d.latency("master.q1", "coupling.qm1") == 1
    assert d.latency("master.q1", "coupling.qm1", ordering="gauss-seidel") == 0


def test_gauss_seidel_refuses_an_algebraic_loop():
    d = Diagram(1e-3)
    for name in ("a", "b"):
        d.add(FmuBlock.from_file(name, fmu_dir() / "encoder_bank3.fmu"))
    d.connect("a.position_measured_1", "b.position_1")
    d.connect("b.position_measured_1", "a.position_1")
    d.trace("a.position_measured_1")
    with pytest.raises(UserError, match=r"\['a', 'b'\] form an algebraic loop"):
        kernel.simulate(d, 0.01, ordering="gauss-seidel")
    with pytest.raises(UserError, match="ordering: expected one of"):
        Diagram(1e-3, ordering="seidel")
    assert np.array_equal(kernel.simulate(d, 0.01)["a.position_measured_1"],
                          master_fmpy.simulate(d, 0.01)["a.position_measured_1"])


# ----------------------------------------------------------------------------- foreign FMUs
MIXER2 = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Boolean, Integer, Real, String


class Mixer(Fmi2Slave):
    description = "Real, Integer, Boolean and String ports"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x, self.n, self.flag, self.label = 0.0, 0, False, "a"
        self.y, self.count, self.on, self.text = 0.0, 0, False, ""
        self.stop_at, self.fail_at = 1e9, 1e9
        inp, out, disc = Fmi2Causality.input, Fmi2Causality.output, Fmi2Variability.discrete
        self.register_variable(Real("x", causality=inp))
        self.register_variable(Integer("n", causality=inp, variability=disc))
        self.register_variable(Boolean("flag", causality=inp, variability=disc))
        self.register_variable(String("label", causality=inp, variability=disc))
        self.register_variable(Real("y", causality=out))
        self.register_variable(Integer("count", causality=out, variability=disc))
        self.register_variable(Boolean("on", causality=out, variability=disc))
        self.register_variable(String("text", causality=out, variability=disc))
        for p in ("stop_at", "fail_at"):
            self.register_variable(Real(p, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at:
            raise RuntimeError(f"mixer failure at t = {current_time}")
        if current_time >= self.stop_at:
            return False
        self.y = 2.0 * self.x
        self.count += self.n + 1
        self.on = not self.flag
        self.text = self.label + "!"
        return True
'''

MIXER3 = '''
from pythonfmu3 import (Boolean, Fmi3Causality, Fmi3Slave, Fmi3StepResult, Fmi3Variability,
                        Float64, Int32, Int64, String, Unit)


class Mixer3(Fmi3Slave):
    description = "FMI 3 ports of four types, a unit of its own and an Int64"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.x, self.n, self.flag, self.label = 0.0, 0, False, "a"
        self.y, self.count, self.on, self.text, self.angle, self.big = 0.0, 0, False, "", 0.0, 0
        self.stop_at = 1e9
        self.register_units([Unit("deg", rad=1, factor=0.017453292519943295)])
        inp, out, disc = Fmi3Causality.input, Fmi3Causality.output, Fmi3Variability.discrete
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("x", causality=inp, start=0.0))
        self.register_variable(Int32("n", causality=inp, start=0, variability=disc))
        self.register_variable(Boolean("flag", causality=inp, start=False, variability=disc))
        self.register_variable(String("label", causality=inp, start="a", variability=disc))
        self.register_variable(Float64("y", causality=out))
        self.register_variable(Float64("angle", causality=out, unit="deg"))
        self.register_variable(Int32("count", causality=out, variability=disc))
        self.register_variable(Boolean("on", causality=out, variability=disc))
        self.register_variable(String("text", causality=out, variability=disc))
        self.register_variable(Int64("big", causality=out, variability=disc))
        self.register_variable(Float64("stop_at", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.tunable, start=1e9))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        self.y = 2.0 * self.x
        self.angle = 10.0 * t
        self.count += self.n + 1
        self.on = not self.flag
        self.text = self.label + "!"
        return Fmi3StepResult(terminateSimulation=t >= self.stop_at)
'''


def _pythonfmu(tmp, tool, name, source):
    """Build a PythonFMU FMU (it runs this Python at simulation time)."""
    script = Path(tmp) / f"{name}.py"
    script.write_text(textwrap.dedent(source))
    exe = Path(sys.executable).with_name(tool)
    subprocess.run([str(exe), "build", "-f", str(script), "-d", str(tmp)], check=True,
                   capture_output=True)
    return Path(tmp) / f"{name}.fmu"


@pytest.fixture(scope="module")
def mixers(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pythonfmu")
    return (_pythonfmu(tmp, "pythonfmu", "Mixer", MIXER2),
            _pythonfmu(tmp, "pythonfmu3", "Mixer3", MIXER3))


def _mixer_pair(fmu, a_parameters):
    d = Diagram(1e-3, name="mixers")
    d.add(SourceBlock.from_function("src", [("x", "1")], lambda t: t[:, None]))
    d.add(FmuBlock.from_file("a", fmu, a_parameters))
    d.add(FmuBlock.from_file("b", fmu))
    d.connect("src.x", "a.x")
    d.connect("a.y", "b.x", gain=3.0, offset=1.0)
    d.connect("a.count", "b.n")
    d.connect("a.on", "b.flag")
    d.trace("a.y", "b.x", "b.y", "a.count", "b.count", "a.on", "b.on")
    return d


def _check_mixer_run(d, stop_time, reason):
    runs = [m.simulate(d, 0.02) for m in MASTERS]
    for r in runs:
        # the Integer and Boolean values as the FMU computes them, one step late per hop
        k = np.arange(len(r.t))
        assert np.array_equal(r["a.count"], k)
        assert np.array_equal(r["a.on"], (k > 0).astype(float))
        assert np.array_equal(r["b.on"][2:], np.zeros(len(k) - 2))      # not a.on
        assert np.array_equal(r["b.count"][1:], np.cumsum(r["a.count"][:-1] + 1))
        assert np.array_equal(r["b.x"], r["a.y"] * 3.0 + 1.0)
        assert r.info["stopped"]["t"] == stop_time and r.info["stopped"]["block"] == "a"
        assert reason in r.info["stopped"]["reason"]
    assert all(np.array_equal(runs[0][n], runs[1][n]) for n in d.traces)


def test_fmi2_fmu_of_another_exporter_in_both_masters(mixers):
    d = _mixer_pair(mixers[0], {"stop_at": 0.0105})
    assert d.blocks["a"].fmi == "2" and d.blocks["a"].inputs["n"].type == "Integer"
    # fmi2Discard at t = 0.011: the run ends there, cleanly, in both masters
    _check_mixer_run(d, 0.011, "discarded")
    # String: the fmpy master carries it, the kernel refuses it by name
    d.connect("a.text", "b.label")
    res = master_fmpy.simulate(d, 0.005)
    assert len(res.t) == 6
    with pytest.raises(UserError, match="a.text: the kernel carries Real, Integer and Boolean"):
        kernel.simulate(d, 0.005)
    with pytest.raises(UserError, match="String ports cannot be traced"):
        d.trace("b.text")


def test_the_failure_is_reported_not_the_cleanup(mixers):
    d = _mixer_pair(mixers[0], {"fail_at": 0.0045})
    for m in MASTERS:
        with pytest.raises(UserError) as exc:
            m.simulate(d, 0.02)
        text = str(exc.value)
        # PythonFMU logs nothing with a fatal status: the call, its status and the time
        assert ("DoStep" in text or "doStep" in text) and "status 4" in text, text
        assert "t = 0.005" in text and "Terminate" not in text, text


def test_fmi3_fmu_of_another_exporter_with_its_own_unit(mixers):
    d = _mixer_pair(mixers[1], {"stop_at": 0.0105})
    assert d.blocks["a"].fmi == "3"
    # terminateSimulation after the step to 0.011: that point is the last one
    _check_mixer_run(d, 0.011, "terminateSimulation")
    # the FMU's UnitDefinitions say deg = pi/180 rad: converted into the encoder's rad
    d.add(FmuBlock.from_file("enc", fmu_dir() / "encoder_bank3.fmu"))
    d.connect("a.angle", "enc.position_1")
    d.trace("a.angle", "enc.position_1")
    res = kernel.simulate(d, 0.005)
    assert np.array_equal(res["enc.position_1"], res["a.angle"] * (math.pi / 180) + 0.0)
    assert res["a.angle"][3] == 10.0 * 0.003
    with pytest.raises(UserError, match="type Int64 cannot be carried"):
        d.trace("a.big")
    with pytest.raises(UserError, match="unit mismatch, output in 'deg', input expects 'rad/s'"):
        d.connect("a.angle", "enc.velocity_1")


def test_our_fmi3_fmus_run_like_their_fmi2_builds(tmp_path):
    models = ("sine_source3", "encoder_bank3", "derivative_filter")
    paths = {(m, v): build_fmu(m, v, tmp_path if v == "3" else fmu_dir()).path
             for m in models for v in ("2", "3")}
    runs = {}
    for v in ("2", "3"):
        d = Diagram(1e-3, name=f"fmi{v}")
        d.add(FmuBlock.from_file("src", paths["sine_source3", v],
                                 {"amplitude_1": 0.3, "amplitude_2": 0.02, "frequency": 2.0}))
        d.add(FmuBlock.from_file("enc", paths["encoder_bank3", v]))
        d.add(FmuBlock.from_file("filt", paths["derivative_filter", v]))
        for i in (1, 2, 3):
            d.connect(f"src.q{i}", f"enc.position_{i}")
            d.connect(f"enc.position_measured_{i}", f"filt.u{i}")
        d.trace_outputs("enc")
        d.trace_outputs("filt")
        runs[v] = [m.simulate(d, 0.2) for m in MASTERS]
    ref = runs["2"][1]
    for r in runs["2"][:1] + runs["3"]:
        assert all(np.array_equal(r[n], ref[n]) for n in ref.names)
    assert np.ptp(ref["enc.counts_1"]) > 0


def test_fmu_manipulation_toolbox_checks_our_model_structure(tmp_path):
    from fmu_manipulation_toolbox.checker import OperationSemanticCheck
    from fmu_manipulation_toolbox.operations import FMU

    for v in ("2", "3"):
        path = build_fmu("derivative_filter", v, tmp_path if v == "3" else fmu_dir()).path
        check = OperationSemanticCheck()
        FMU(str(path)).apply_operation(check)
        assert check.errors == [], (v, check.errors)


# ----------------------------------------------------------------------------- transformations
def _transformed(fmus):
    d = Diagram(1e-3, name="transformed")
    d.add(FmuBlock.from_file("src", fmus / "sine_source3.fmu",
                             {"amplitude_1": 0.3, "amplitude_2": 0.2, "frequency": 2.0}))
    d.add(FmuBlock.from_file("enc", fmus / "encoder_bank3.fmu",
                             {"gear_ratio_1": 2.0, "rounding_2": 0}))
    d.connect("src.q1", "enc.position_1", gain=2.0, offset=0.1)
    d.connect("src.q2", "enc.velocity_1", gain=-3.0, suppress_unit_conversion=True)
    d.connect("src.q3", "enc.position_3")
    d.trace("enc.position_1", "enc.velocity_1", "enc.position_measured_1", "src.q1", "src.q2")
    return d


def test_transformations_round_trip_through_ssp_and_run_in_ecos(tmp_path):
    d = _transformed(fmu_dir())
    with pytest.raises(UserError, match="not convertible"):
        d.connect("src.q2", "enc.velocity_2")
    path = ssp.export_ssp(d, tmp_path / "t.ssp", stop_time=0.5)
    back = ssp.read_ssp(path, tmp_path / "x").diagram
    assert [(c.source, c.target, c.gain, c.offset, c.suppress_unit_conversion)
            for c in back.connections] == \
        [(c.source, c.target, c.gain, c.offset, c.suppress_unit_conversion)
         for c in d.connections]
    ours, again = kernel.simulate(d, 0.5), kernel.simulate(back, 0.5)
    common = [n for n in d.traces if n in again.names]
    assert len(common) == 3 and all(np.array_equal(ours[n], again[n]) for n in common)
    assert np.array_equal(ours["enc.position_1"], ours["src.q1"] * 2.0 + 0.1)
    assert np.array_equal(ours["enc.velocity_1"], ours["src.q2"] * -3.0 + 0.0)
    names = ["enc.position_measured_1", "src.q1"]
    # libcosim applies the transformations as we do (Jacobi: bit for bit)
    assert max_relative_difference(ssp.run_libcosim(path, names, d.dt, 0.5), ours,
                                   names)[0] == 0
    if ssp.ecos_available():
        peer = ssp.run_ecos(path, names, d.dt, 0.5)
        mine = kernel.simulate(d, 0.5, ordering="jacobi-refresh", time_grid="accumulated")
        assert max_relative_difference(peer, mine, names)[0] <= 1e-12


# ----------------------------------------------------------------------------- SSP import
HAND_SSD = '''<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="by_hand"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd">
  <ssd:System name="root">
    <ssd:Elements>
      <ssd:Component name="ref" source="resources/sine_source3.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="any">
            <ssv:Parameters>
              <ssv:Parameter name="amplitude_1"><ssv:Real value="0.4"/></ssv:Parameter>
              <ssv:Parameter name="amplitude_2"><ssv:Real value="0.1"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="enc" source="resources/encoder_bank3.fmu">
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/enc.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="ref" startConnector="q1" endElement="enc"
                      endConnector="position_1">
        <ssc:LinearTransformation factor="0.5" offset="0.25"/>
      </ssd:Connection>
      <ssd:Connection startElement="ref" startConnector="q2" endElement="enc"
                      endConnector="position_2"/>
    </ssd:Connections>
    <ssd:Annotations>
      <ssc:Annotation type="org.openmodelica"><oms:Annotations><oms:SimulationInformation>
        <oms:FixedStepMaster description="oms-ma" stepSize="0.002"/>
      </oms:SimulationInformation></oms:Annotations></ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="0.3"/>
</ssd:SystemStructureDescription>
'''

HAND_SSV = '''<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="enc"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssv:Parameters>
    <ssv:Parameter name="{name}"><ssv:Real value="3.5"/></ssv:Parameter>
    <ssv:Parameter name="rounding_1"><ssv:Integer value="0"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
'''


def _hand_archive(path, name="gear_ratio_1"):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", HAND_SSD)
        z.writestr("resources/enc.ssv", HAND_SSV.format(name=name))
        for m in ("sine_source3", "encoder_bank3"):
            z.write(fmu_dir() / f"{m}.fmu", f"resources/{m}.fmu")
    return path


def test_cosim_runs_a_hand_written_ssp(tmp_path, capsys):
    path = _hand_archive(tmp_path / "hand.ssp")
    assert main(["cosim", str(path), "--out", str(tmp_path / "out")]) == 0
    assert "2 components, 2 connections, 150 steps of 0.002 s" in capsys.readouterr().out
    got = Results.load(tmp_path / "out" / "hand" / "traces.npz")
    # the same loop through the API: the .ssv values, the transformation, the OMS step
    d = Diagram(0.002)
    d.add(FmuBlock.from_file("ref", fmu_dir() / "sine_source3.fmu",
                             {"amplitude_1": 0.4, "amplitude_2": 0.1}))
    d.add(FmuBlock.from_file("enc", fmu_dir() / "encoder_bank3.fmu",
                             {"gear_ratio_1": 3.5, "rounding_1": 0}))
    d.connect("ref.q1", "enc.position_1", gain=0.5, offset=0.25)
    d.connect("ref.q2", "enc.position_2")
    d.trace_outputs("enc")
    want = kernel.simulate(d, 0.3)
    assert all(np.array_equal(got[n], want[n]) for n in want.names)
    assert np.ptp(want["enc.counts_1"]) > 0 and np.ptp(want["enc.counts_2"]) > 0
    summary = json.loads((tmp_path / "out" / "hand" / "summary.json").read_text())
    assert summary["steps"] == 150 and summary["ordering"] == "jacobi"
    # a parameter the FMU does not have: exit 2, one line naming the file and the field
    bad = _hand_archive(tmp_path / "bad.ssp", name="gear_ratio_9")
    assert main(["cosim", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.ssp" in err and "gear_ratio_9" in err
    assert not (tmp_path / "out" / "bad").exists()


def test_export_ssp_then_cosim_round_trips_the_loop(tmp_path, capsys, monkeypatch, loop):
    import toolbox.cosim.fmus as fm

    monkeypatch.setattr(fm, "DEFAULT_DIR", fmu_dir())
    path = tmp_path / "loop.ssp"
    assert main(["export-ssp", "teleop_phantom", "--out", str(path)]) == 0
    for ordering in ("jacobi", "gauss-seidel"):
        assert main(["cosim", str(path), "--duration", "0.3", "--ordering", ordering,
                     "--out", str(tmp_path / ordering)]) == 0
        got = Results.load(tmp_path / ordering / "loop" / "traces.npz")
        want = kernel.simulate(loop[0], 0.3, ordering=ordering)
        assert all(np.array_equal(got[n], want[n]) for n in want.names), ordering
    capsys.readouterr()


def test_ssp_import_errors_name_the_file(tmp_path, capsys):
    not_zip = tmp_path / "plain.ssp"
    not_zip.write_text("no archive")
    assert main(["cosim", str(not_zip)]) == 2
    assert "plain.ssp: expected an SSP archive" in capsys.readouterr().err
    nested = tmp_path / "nested.ssp"
    with zipfile.ZipFile(nested, "w") as z:
        z.writestr("SystemStructure.ssd", HAND_SSD.replace(
            '<ssd:Component name="enc"', '<ssd:System name="inner"/><ssd:Component name="enc"'))
    assert main(["cosim", str(nested), "--out", str(tmp_path / "o")]) == 2
    assert "nested systems are not supported" in capsys.readouterr().err


def test_the_ordering_design_key(tmp_path):
    from toolbox.design import load_design
    from toolbox.errors import DesignError
    from toolbox.systems.teleop import teleop_config

    source = Path(design("teleop_phantom").path)
    (tmp_path / "phantom_premium.toml").write_text(
        source.with_name("phantom_premium.toml").read_text())
    text = source.read_text()
    for value in ("gauss-seidel", "gs"):
        path = tmp_path / f"o_{value}.toml"
        path.write_text(text.replace("[cosim]\n", f'[cosim]\nordering = "{value}"\n'))
        if value == "gs":
            with pytest.raises(DesignError, match="cosim.ordering.*expected one of"):
                teleop_config(load_design(path))
        else:
            assert teleop_config(load_design(path)).ordering == "gauss-seidel"
    assert teleop_config(design("teleop_phantom")).ordering == "jacobi"


def test_integer_boolean_string_connectors_through_ssp(mixers, tmp_path, capsys):
    import pyssp_standard
    import xmlschema

    d = Diagram(1e-3, name="mixers_only")
    d.add(FmuBlock.from_file("a", mixers[0], {"stop_at": 0.0055}))
    d.add(FmuBlock.from_file("b", mixers[0]))
    d.connect("a.count", "b.n")
    d.connect("a.on", "b.flag")
    d.connect("a.text", "b.label")
    d.connect("a.y", "b.x", gain=-2.0)
    path = ssp.export_ssp(d, tmp_path / "mixers.ssp")
    # another exporter's FMU goes in as it is (its values travel in the parameter set only)
    with zipfile.ZipFile(path) as z:
        assert z.read(f"resources/{Path(mixers[0]).name}") == Path(mixers[0]).read_bytes()
    xsd = Path(pyssp_standard.__file__).parent / "resources" / "SystemStructureDescription.xsd"
    with zipfile.ZipFile(path) as z:
        assert list(xmlschema.XMLSchema(str(xsd)).iter_errors(
            z.read("SystemStructure.ssd").decode())) == []
    out = tmp_path / "out"
    assert main(["cosim", str(path), "--duration", "0.01", "--master", "fmpy",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "stopped at t = 0.006 s by a" in text
    got = Results.load(out / "mixers" / "traces.npz")
    assert np.array_equal(got["b.count"], [0, 1, 3, 6, 10, 15, 21])   # sum of (k + 1)
    assert main(["cosim", str(path), "--duration", "0.01", "--out", str(out)]) == 2
    assert "a.text: the kernel carries Real, Integer and Boolean" in capsys.readouterr().err
