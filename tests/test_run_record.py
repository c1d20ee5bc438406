"""A command's output folder says whether its run completed, and never mixes two runs."""

import json
import os
import time

import pytest

from toolbox.io import RUN_RECORD, run_record


def _record(out):
    return json.loads((out / RUN_RECORD).read_text())


def test_older_run_files_removed_user_files_kept(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    os.utime(out / "notes.txt", (time.time() - 10, time.time() - 10))
    with run_record(out, "tics test"):
        (out / "a.csv").write_text("1")
        (out / "sub").mkdir()
        (out / "sub" / "b.png").write_text("2")
    assert _record(out) == {"command": "tics test", "complete": True,
                            "files": ["a.csv", "sub/b.png"]}
    time.sleep(1.05)  # the next run starts in a later second than the first wrote
    with run_record(out, "tics test"):
        (out / "a.csv").write_text("3")
    assert _record(out)["files"] == ["a.csv"] and _record(out)["complete"]
    assert not (out / "sub" / "b.png").exists()      # the older run's file
    assert (out / "notes.txt").read_text() == "mine"  # never listed: never removed


def test_bad_input_loses_nothing(tmp_path):
    out = tmp_path / "out"
    with run_record(out, "tics test"):
        (out / "a.csv").write_text("1")
    before = (out / RUN_RECORD).read_text()
    time.sleep(1.05)
    with pytest.raises(ValueError):
        with run_record(out, "tics test"):
            raise ValueError("bad design")
    assert (out / RUN_RECORD).read_text() == before
    assert (out / "a.csv").read_text() == "1"
    fresh = tmp_path / "fresh"
    with pytest.raises(ValueError):
        with run_record(fresh, "tics test"):
            raise ValueError("bad design")
    assert not fresh.exists()


def test_failure_after_writing_is_marked_and_cleaned_by_the_next_run(tmp_path):
    out = tmp_path / "out"
    with run_record(out, "tics test"):
        (out / "old.csv").write_text("1")
    time.sleep(1.05)
    with pytest.raises(KeyboardInterrupt):
        with run_record(out, "tics test"):
            (out / "partial.csv").write_text("2")
            raise KeyboardInterrupt
    rec = _record(out)
    assert rec["complete"] is False and set(rec["files"]) == {"old.csv", "partial.csv"}
    time.sleep(1.05)
    with run_record(out, "tics test"):
        (out / "new.csv").write_text("3")
    assert sorted(p.name for p in out.iterdir()) == sorted(["new.csv", RUN_RECORD])


def test_cli_bad_input_leaves_no_folder_and_no_record(tmp_path):
    from toolbox.cli import main

    out = tmp_path / "fig"
    assert main(["cosim", "no_such_design", "--out", str(out)]) == 2
    assert not out.exists()   # bad input: nothing written


def test_library_writers_record_their_run_and_the_command_owns_a_nested_one(tmp_path):
    # A library caller of synthesize_filter(out=...) gets the record a `tics synthesize`
    # run leaves; inside the command's own record the library adds none of its own.
    import toolbox

    out = tmp_path / "lib"
    run = toolbox.synthesize_filter("phantom_premium", out=out, bandwidth_hz=20.0,
                                    max_delay_s=0.02, max_order=1, mc_samples=0, front=False)
    rec = _record(out)
    assert rec["command"] == "toolbox.synthesize_filter()" and rec["complete"]
    assert "synthesis.json" in rec["files"] and run.summary["design_toml"]
    assert (out / rec["files"][0]).is_file()
    outer = tmp_path / "cli"
    with run_record(outer, "tics synthesize"):
        toolbox.synthesize_filter("phantom_premium", out=outer, bandwidth_hz=20.0,
                                  max_delay_s=0.02, max_order=1, mc_samples=0, front=False)
        assert _record(outer) == {"command": "tics synthesize", "complete": False,
                                  "pid": os.getpid(), "files": []}
    rec = _record(outer)
    assert rec["command"] == "tics synthesize" and rec["complete"]
    assert "synthesis.json" in rec["files"]


def test_diagnose_logs_records_its_run(tmp_path, monkeypatch):
    # The wiring only: the outputs (FMU builds, report) replaced by one file, so that the
    # test does not pay for them; what they are is tested in test_diagnose_outputs.py.
    import toolbox
    from toolbox.diagnose import report
    from toolbox.diagnose.generate import write_log
    from toolbox.io import write_json

    def outputs(diag, out):
        data = {"log": str(diag.log), "design": diag.design.name, "cause": diag.cause,
                "joint": diag.joint, "parameters": diag.parameters, "evidence": [],
                "gain": diag.gain}
        write_json(out / "diagnosis.json", data)
        return data

    monkeypatch.setattr(report, "write_outputs", outputs)
    log = tmp_path / "backlash.csv"
    write_log(log, "backlash", seed=3, design="prr_example", duration=2.0)
    out = tmp_path / "diag"
    d = toolbox.diagnose_logs(log, "prr_example", out=out)
    assert _record(out) == {"command": "toolbox.diagnose_logs()", "complete": True,
                            "files": ["diagnosis.json"]}
    assert d.cause == "backlash"
