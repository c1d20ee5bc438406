"""SSP export: the archive libcosim runs gives our master's traces; its FMUs carry the blocks'
parameter values as their own defaults."""

import xml.etree.ElementTree as ET
import zipfile

import pytest

from cosim_helpers import design, fmu_dir
from toolbox.cli import main
from toolbox.cosim import kernel, ssp
from toolbox.cosim.blocks import FmuBlock, SourceBlock
from toolbox.cosim.diagram import Diagram
from toolbox.cosim.results import max_relative_difference
from toolbox.systems.teleop import teleop_diagram
from toolbox.errors import UserError

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = teleop_diagram(design("teleop_phantom"), fmu_dir=fmu_dir())
    path = ssp.export_ssp(d, tmp_path_factory.mktemp("ssp") / "teleop.ssp", stop_time=1.5)
    return d, path


def test_archive_structure(exported):
    d, path = exported
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    # one FMU per model and set of parameter values, named after the blocks that use it; the
    # coupling runs at its model's defaults and keeps its plain FMU
    assert names == {"SystemStructure.ssd", "resources/teleop_master.master.fmu",
                     "resources/teleop_slave.slave.fmu", "resources/virtual_coupling.fmu",
                     "resources/encoder_bank3.enc_m.enc_s.fmu",
                     "resources/derivative_filter.filt_m.filt_s.fmu"}
    assert d.blocks["enc_m"].parameters == d.blocks["enc_s"].parameters
    comps = root.findall(".//ssd:Component", NS)
    assert sorted(c.get("name") for c in comps) == sorted(d.blocks)
    assert {c.get("name"): c.get("source") for c in comps}["enc_s"] == \
        "resources/encoder_bank3.enc_m.enc_s.fmu"
    assert len(root.findall(".//ssd:Connection", NS)) == len(d.connections) == 36
    kp = [p for p in root.findall(".//ssv:Parameter", NS) if p.get("name") == "Kd"]
    assert float(kp[0][0].get("value")) == d.blocks["coupling"].parameters["Kd"]


def test_libcosim_runs_the_archive_like_our_master(exported):
    d, path = exported
    # no step-size argument: libcosim reads the OSP annotation of the archive
    peer = ssp.run_libcosim(path, d.traces, d.dt, 1.5, step_size_argument=False)
    ours = kernel.simulate(d, 1.5)
    assert peer.names == ours.names and len(peer.t) == len(ours.t) == 1501
    # the wall is met in this run: the comparison covers the contact
    assert ours["slave.penetration"].max() > 1e-4
    # both masters hand the FMUs the same nanosecond-grid step sizes in the same order, so
    # the traces agree bit for bit (measured 0 over 15 s); 1e-9 leaves room for a peer that
    # rounds step sizes differently
    diff, where = max_relative_difference(peer, ours)
    assert diff <= 1e-9, where


def test_archive_fmus_carry_the_parameter_values_as_their_defaults(exported, tmp_path):
    """A tool that applies no parameter set must run the design: every FMU of the archive
    starts at the block's values in its XML and in its binary, and stays a valid FMU."""
    from fmpy import simulate_fmu

    from toolbox.fmi.build import fmu_with_start_values
    from toolbox.fmi.validate import fmu_problems

    d, path = exported
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp_path)
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    source = {c.get("name"): tmp_path / c.get("source")
              for c in root.findall(".//ssd:Component", NS)}
    for name, b in d.blocks.items():
        with zipfile.ZipFile(source[name]) as z:
            md = ET.fromstring(z.read("modelDescription.xml"))
        start = {v.get("name"): v[0].get("start") for v in md.iter("ScalarVariable")}
        for k, v in b.parameters.items():
            assert type(v)(start[k]) == v, (name, k)
    for fmu in sorted(set(source.values())):
        assert fmu_problems(fmu) == [], fmu.name
    # the binary's defaults: the master plant, given only its inputs, starts at the
    # design's configuration (its model's default is 0)
    res = simulate_fmu(str(source["master"]), stop_time=1e-3, output_interval=1e-3,
                       output=["q1"])
    assert res["q1"][0] == d.blocks["master"].parameters["q1_start"] == 0.1
    # built once: the next export finds it in the build cache
    again = fmu_with_start_values(d.blocks["master"].path, d.blocks["master"].parameters)
    assert not again[0].rebuilt and again[1]["q1_start"] == 0.1


def test_an_fmu_that_is_not_a_current_build_goes_in_as_it_is(tmp_path):
    """An FMU whose description is not what building its model writes today (an older
    build, or edited) cannot be rebuilt with other defaults without changing the model: it is
    copied unchanged and its values travel in the parameter set only."""
    from toolbox.fmi.build import fmu_with_start_values, tics_build_of

    plain = fmu_dir() / "encoder_bank3.fmu"
    assert tics_build_of(plain) == ("encoder_bank3", "2", {})
    old = tmp_path / "old_encoder.fmu"
    with zipfile.ZipFile(plain) as src, zipfile.ZipFile(old, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'description="', b'description="older ', 1)
            dst.writestr(item, data)
    assert tics_build_of(old) is None and fmu_with_start_values(old, {"seed": 3}) is None
    d = Diagram(1e-3, name="old")
    d.add(FmuBlock.from_file("enc", old, {"seed": 3}))
    d.add(FmuBlock.from_file("plain", plain))
    with zipfile.ZipFile(ssp.export_ssp(d, tmp_path / "old.ssp")) as z:
        assert z.read("resources/old_encoder.fmu") == old.read_bytes()
        assert z.read("resources/encoder_bank3.fmu") == plain.read_bytes()
        assert "seed" in z.read("SystemStructure.ssd").decode()


def test_in_process_blocks_cannot_be_exported(tmp_path):
    d = Diagram(1e-3)
    d.add(SourceBlock.from_function("src", [("q", "rad")], lambda t: t[:, None]))
    with pytest.raises(UserError, match="in-process source block"):
        ssp.export_ssp(d, tmp_path / "x.ssp")


def test_export_ssp_command(tmp_path, capsys, monkeypatch):
    import toolbox.cosim.fmus as fm

    monkeypatch.setattr(fm, "DEFAULT_DIR", fmu_dir())
    assert main(["export-ssp", "teleop_phantom", "--out", str(tmp_path / "loop.ssp")]) == 0
    assert zipfile.is_zipfile(tmp_path / "loop.ssp")
    assert "7 FMUs" in capsys.readouterr().out
    assert main(["export-ssp", "teleop_phantom", "--out", str(tmp_path / "loop.zip")]) == 2
    assert "expected a file name ending in .ssp" in capsys.readouterr().err
    assert main(["export-ssp", "phantom_experiment", "--out", str(tmp_path / "e.ssp")]) == 0
    with zipfile.ZipFile(tmp_path / "e.ssp") as z:
        assert "resources/sine_source3.reference.fmu" in z.namelist()
    capsys.readouterr()
    assert main(["export-ssp", "prr_example", "--out", str(tmp_path / "p.ssp")]) == 2
    assert "nothing to co-simulate" in capsys.readouterr().err


def test_experiment_exports_with_its_reference_fmu(tmp_path):
    from toolbox.studies.phantom_experiment import experiment_diagram

    dz = design("phantom_experiment")
    fmu = experiment_diagram(dz, dz.trajectory, None, fmu_dir() / "encoder_bank3.fmu",
                             source_fmu=fmu_dir() / "sine_source3.fmu")
    inproc = experiment_diagram(dz, dz.trajectory, None, fmu_dir() / "encoder_bank3.fmu")
    path = ssp.export_ssp(fmu, tmp_path / "experiment.ssp")
    peer = ssp.run_libcosim(path, fmu.traces, fmu.dt, 1.0)
    ours = kernel.simulate(fmu, 1.0)
    diff, where = max_relative_difference(peer, ours)
    assert diff <= 1e-9, where
    # the reference FMU counts steps (t = k dt), the source block uses nanosecond times:
    # the sines differ by round-off only, and no count flips
    ref = kernel.simulate(inproc, 1.0)
    diff, where = max_relative_difference(ours, ref)
    assert diff <= 1e-12, where
