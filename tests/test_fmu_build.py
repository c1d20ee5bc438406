"""Building FMUs: validation, archive layout, exported symbols, incremental rebuilds,
compiler errors, the `tics fmu build` command, and rebuilding from sources/ with fmpy."""

import os
import shutil
import subprocess
import sys
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

import fmu_helpers as H
from toolbox.cli import main
from toolbox.errors import UserError
from toolbox.fmi import build as fmi_build


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_every_fmu_validates_without_problems(fmi):
    for model in H.MODELS:
        path = H.fmu_path(model, fmi)
        assert validate_fmu(str(path)) == [], path
    # the command-line validator as a user runs it (the same validate_fmu, once per version)
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate",
                           str(H.fmu_path(H.MODELS[-1], fmi))], capture_output=True, text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout


@pytest.mark.parametrize("fmi,platform", [("2", "linux64"), ("3", "x86_64-linux")])
def test_archive_holds_binary_and_sources(fmi, platform):
    with zipfile.ZipFile(H.fmu_path("encoder", fmi)) as z:
        names = set(z.namelist())
    assert f"binaries/{platform}/encoder.so" in names
    assert {"sources/core.c", "sources/model.c", "sources/runtime.h", "sources/encoder_eq.c",
            "sources/encoder_eq.h", f"sources/fmi{fmi}.c"} <= names
    assert ("sources/buildDescription.xml" in names) == (fmi == "3")


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs binutils nm")
def test_only_fmi_functions_are_exported(tmp_path):
    for fmi, prefix in (("2", "fmi2"), ("3", "fmi3")):
        with zipfile.ZipFile(H.fmu_path("phantom_plant", fmi)) as z:
            lib = tmp_path / f"p{fmi}.so"
            plat = fmi_build.PLATFORM_DIR[fmi]
            lib.write_bytes(z.read(f"binaries/{plat}/phantom_plant.so"))
        out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True,
                             text=True, check=True).stdout
        symbols = [line.split()[-1] for line in out.splitlines() if line.strip()]
        assert symbols and all(s.startswith(prefix) for s in symbols), symbols


def test_rebuild_is_incremental(tmp_path):
    first = fmi_build.build_fmu("encoder", "2", tmp_path)
    mtime = first.path.stat().st_mtime_ns
    second = fmi_build.build_fmu("encoder", "2", tmp_path)
    assert first.rebuilt and not second.rebuilt and first.path.stat().st_mtime_ns == mtime
    forced = fmi_build.build_fmu("encoder", "2", tmp_path, force=True)
    assert forced.rebuilt
    # identical inputs give an identical archive
    assert forced.path.read_bytes() == H.fmu_path("encoder", "2").read_bytes()
    first.path.write_bytes(b"damaged")          # a damaged output is rebuilt, not trusted
    assert fmi_build.build_fmu("encoder", "2", tmp_path).rebuilt


def test_missing_compiler_and_failed_build_are_user_errors(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-tics")
    with pytest.raises(UserError, match="no-such-compiler-tics.*not found"):
        fmi_build.build_fmu("encoder", "2", tmp_path)
    monkeypatch.delenv("CC")
    monkeypatch.setattr(fmi_build, "CFLAGS", fmi_build.CFLAGS + ("-fno-such-flag-tics",))
    with pytest.raises(UserError) as err:
        fmi_build.build_fmu("encoder", "2", tmp_path)
    assert "building encoder (FMI 2) failed" in str(err.value)
    assert "-fno-such-flag-tics" in str(err.value)     # the compiler's own message


def test_tics_fmu_build_command(tmp_path, capsys):
    assert main(["fmu", "build", "encoder", "joint_plant", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "encoder.fmu").is_file() and (tmp_path / "joint_plant.fmu").is_file()
    assert main(["fmu", "build", "encoder", "--fmi", "3", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "encoder-fmi3.fmu").is_file()
    assert main(["fmu", "build", "encoder", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "[1/2] encoder (FMI 2): built" in err and "up to date" in err
    assert main(["fmu", "build", "no_such_model", "--out", str(tmp_path)]) == 2
    assert "unknown FMU model 'no_such_model'" in capsys.readouterr().err


# the cmake that fmpy compile runs may come with the venv (the cmake wheel)
_PATH = os.pathsep.join([os.path.dirname(sys.executable), os.environ.get("PATH", "")])


@pytest.mark.skipif(shutil.which("cmake", path=_PATH) is None, reason="fmpy compile needs cmake")
@pytest.mark.parametrize("fmi", ["2", "3"])
def test_fmpy_compile_rebuilds_from_sources(tmp_path, fmi, monkeypatch):
    from fmpy.build import build_platform_binary

    monkeypatch.setenv("PATH", _PATH)
    unzip = tmp_path / "fmu"
    fmpy.extract(str(H.fmu_path("encoder", fmi)), str(unzip))
    shutil.rmtree(unzip / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(str(unzip), build_dir=str(tmp_path / "cmake"))
    if shutil.which("nm"):
        lib = next((unzip / "binaries").rglob("encoder.so"))
        out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True,
                             text=True, check=True).stdout
        assert all(line.split()[-1].startswith(f"fmi{fmi}")
                   for line in out.splitlines() if line.strip())
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as z:
        for f in unzip.rglob("*"):
            if f.is_file():
                z.write(f, f.relative_to(unzip).as_posix())
    n = 300
    t = np.arange(n) * 1e-3
    signal = np.array([(ti, 0.77 * ti, 0.77) for ti in t],
                      dtype=[("time", float), ("position", float), ("velocity", float)])
    kw = dict(stop_time=t[-1], step_size=1e-3, output_interval=1e-3, input=signal,
              output=["counts", "position_measured"])
    a = fmpy.simulate_fmu(str(rebuilt), **kw)
    b = fmpy.simulate_fmu(str(H.fmu_path("encoder", fmi)), **kw)
    np.testing.assert_array_equal(a["counts"], b["counts"])
    assert len(np.unique(a["counts"])) > 50


def test_a_cached_build_is_copied_not_compiled_again(tmp_path, monkeypatch):
    cached = fmi_build.build_fmu("encoder", "2")            # the build cache's own
    monkeypatch.setattr(fmi_build, "_compile", lambda *a: pytest.fail("compiled again"))
    copy = fmi_build.build_fmu("encoder", "2", tmp_path)
    assert copy.rebuilt and copy.path.read_bytes() == cached.path.read_bytes()
    assert not fmi_build.build_fmu("encoder", "2", tmp_path).rebuilt
