"""The measured data sets of data/: files intact, and the independent figures of SOURCE.md
reproduce from the data.

Each data set's ``analysis.py`` (numpy/scipy only, no tics code) recomputes the figures; the
values are read from the table "Figures checked by tests/test_realdata_sources.py" of the set's
``SOURCE.md`` and must agree to the last digit printed there.
"""
import hashlib
import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from toolbox.design import load_design
from toolbox.diagnose.log import read_log

ROOT = Path(__file__).resolve().parents[1]
SETS = ("lara8-dual-encoder", "micromouse-encoders", "sts3215-backlash")
# (set, design, log file, joints, samples as SOURCE.md states) for the logs a design maps
LOGS = (("lara8-dual-encoder", "lara8_axis3", "validate.csv", 1, 1832),
        ("lara8-dual-encoder", "lara8_arm", "jogging_linear_mass.csv", 6, 1247),
        ("micromouse-encoders", "micromouse_wheel", "encoders3.csv", 1, 770),
        ("sts3215-backlash", "sts3215_backlash", "motor_telemetry_single.csv", 1, 273))
FILE_ROW = re.compile(r"`([\w.-]+\.(?:csv|mat))`.*?`([0-9a-f]{64})`")
FIGURE_ROW = re.compile(r"^\|\s*`([\w.]+)`\s*\|\s*([-+0-9.eE]+|True|False)\s*\|\s*$")


def _source(name):
    return (ROOT / "data" / name / "SOURCE.md").read_text(encoding="utf-8")


def _files(name):
    """(file, sha256) pairs listed in SOURCE.md; skip the set when its data are not present."""
    pairs = FILE_ROW.findall(_source(name))
    assert pairs, f"data/{name}/SOURCE.md lists no file with its sha256"
    missing = [f for f, _ in pairs if not (ROOT / "data" / name / f).is_file()]
    if missing:
        pytest.skip(f"data/{name}: data files not present: {', '.join(missing)}")
    return pairs


def _stated_figures(name):
    text = _source(name).split("## Figures checked by", 1)[1]
    rows = [FIGURE_ROW.match(line) for line in text.splitlines()]
    return {m.group(1): m.group(2) for m in rows if m}


def _analysis(name):
    spec = importlib.util.spec_from_file_location(f"analysis_{name.replace('-', '_')}",
                                                  ROOT / "data" / name / "analysis.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _agrees(computed, stated):
    """True when `computed`, rounded to the digits of `stated`, equals it."""
    if stated in ("True", "False"):
        return bool(computed) == (stated == "True")
    decimals = len(stated.split(".")[1]) if "." in stated else 0
    return abs(float(computed) - float(stated)) <= 0.5 * 10.0 ** -decimals * (1 + 1e-9)


@pytest.mark.parametrize("name", SETS)
def test_files_are_the_upstream_bytes(name):
    for file, digest in _files(name):
        data = (ROOT / "data" / name / file).read_bytes()
        assert hashlib.sha256(data).hexdigest() == digest, f"data/{name}/{file} changed"


@pytest.mark.parametrize("name", SETS)
def test_independent_figures_reproduce(name):
    _files(name)
    stated = _stated_figures(name)
    assert len(stated) >= 10, f"data/{name}/SOURCE.md states too few figures"
    computed = _analysis(name).figures()
    assert set(stated) <= set(computed), sorted(set(stated) - set(computed))
    wrong = {key: (computed[key], value) for key, value in stated.items()
             if not _agrees(computed[key], value)}
    assert not wrong, f"data/{name}: computed vs stated {wrong}"


def test_agreement_rule_can_fail():
    assert _agrees(3.9986, "3.9986") and _agrees(36106.4, "36106")
    assert not _agrees(36107.0, "36106") and not _agrees(0.3, "0.288")
    assert not _agrees(False, "True")


@pytest.mark.parametrize("name, design, file, joints, rows", LOGS)
def test_design_reads_the_log(name, design, file, joints, rows):
    _files(name)
    log = read_log(str(ROOT / "data" / name / file), load_design(design))
    assert (log.n_samples, log.n_joints) == (rows, joints)
    assert np.all(np.isfinite(log.q))


def test_servo_time_stamps_read_as_the_independent_analysis_times_them():
    """The ISO 8601 column, read by tics, gives SOURCE.md's period figures (the analysis
    parses the stamps with its own code)."""
    name = "sts3215-backlash"
    _files(name)
    stated = _stated_figures(name)
    log = read_log(str(ROOT / "data" / name / "motor_telemetry_single.csv"),
                   load_design("sts3215_backlash"))
    dt_ms = 1e3 * np.diff(log.t)
    assert _agrees(np.median(dt_ms), stated["single.period_ms"])
    assert _agrees(dt_ms.std(), stated["single.period_std_ms"])


def _diagnose(name, design, file):
    from toolbox.diagnose.diagnosis import diagnose

    return diagnose(str(ROOT / "data" / name / file), load_design(design))


@pytest.mark.parametrize("file", ["encoders1.csv", "encoders3.csv", "encoders5.csv"])
def test_micromouse_drive_names_no_encoder_effect(file):
    """The independent analysis finds an ideal quantizer (steady count steps on two adjacent
    levels only); the drive's unmodelled speed creep is not sample jitter."""
    _files("micromouse-encoders")
    r = _diagnose("micromouse-encoders", "micromouse_wheel", file)
    assert r.mode == "statistics" and r.cause == "none", r.evidence


def test_lara8_axis3_states_the_elasticity_it_does_not_name():
    """Joint 3's torsion against torque: the fitted stiffness is the independent analysis's,
    and the evidence says why it is not named (its gain, short of the criterion, with the
    residual's correlation) instead of leaving it to the candidate list."""
    _files("lara8-dual-encoder")
    stated = float(_stated_figures("lara8-dual-encoder")["validate.joint3.stiffness_Nm_per_rad"])
    r = _diagnose("lara8-dual-encoder", "lara8_axis3", "validate.csv")
    assert r.cause == "unexplained", r.evidence
    fit = next(c for c in r.candidates if c["cause"] == "elasticity")
    assert fit["parameters"]["stiffness"] == pytest.approx(stated, rel=1e-3)
    assert any(e.startswith("elasticity on joint 1") and "short of the 10" in e
               for e in r.evidence), r.evidence
