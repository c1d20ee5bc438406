"""The kernel on two threads gives the bits of one thread: traces under every ordering and
whatever the split, an FMU's failure mid-run (the same error text), an FMU that ends the
run (the same last point and reason), two runs at once in two Python threads. Nothing is
timed here (docs/benchmarks.md has the speed)."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from cosim_helpers import design, fmu_dir
from test_cosim_exchange import MIXER2, MIXER3, _hand_archive, _mixer_pair, _pythonfmu

from toolbox.cosim import kernel
from toolbox.errors import UserError
from toolbox.systems.teleop import teleop_diagram

DURATION = 1.0          # 1000 steps: 64 timed on one thread, the rest on two

#: the teleoperation FMUs on the worker thread (1) under two other splits than the timed one
SPLITS = ({"master": 1, "slave": 0, "enc_m": 0, "filt_m": 0, "enc_s": 0, "filt_s": 0,
           "coupling": 0},
          {"master": 0, "slave": 1, "enc_m": 1, "filt_m": 0, "enc_s": 1, "filt_s": 0,
           "coupling": 1})


def _same(a, b, names):
    return [n for n in names if not np.array_equal(a[n], b[n])]


@pytest.fixture(scope="module")
def loop():
    return teleop_diagram(design("teleop_phantom"), fmu_dir=fmu_dir())


@pytest.mark.parametrize("ordering", ["jacobi", "jacobi-refresh", "gauss-seidel"])
def test_two_threads_give_the_bits_of_one_under_every_ordering_and_split(loop, ordering):
    one = kernel.simulate(loop, DURATION, ordering=ordering, threads=1)
    assert one.info["threads"] == 1 and one.info["two_thread_steps"] == 0
    for split in SPLITS:
        two = kernel.simulate(loop, DURATION, ordering=ordering, threads=2, split=split)
        # a forced split runs every step after the timed ones on two threads
        assert two.info["threads"] == 2
        assert two.info["two_thread_steps"] == one.info["steps"] - kernel.CALIBRATION_STEPS
        assert two.info["split"][1] == [n for n, lane in split.items() if lane == 1]
        assert not _same(one, two, loop.traces), ordering
    # the timed split (and the switching between one and two threads it may do)
    timed = kernel.simulate(loop, DURATION, ordering=ordering, threads=2)
    assert sorted(timed.info["split"][0] + timed.info["split"][1]) == sorted(SPLITS[0])
    assert min(map(len, timed.info["split"])) >= 1
    assert set(timed.info["fmu_us_per_step"]) == set(SPLITS[0])
    assert not _same(one, timed, loop.traces)


def test_two_runs_at_once_in_two_python_threads(loop):
    alone = kernel.simulate(loop, DURATION, threads=2, split=SPLITS[1])
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(lambda s: kernel.simulate(loop, DURATION, threads=2, split=s),
                             SPLITS))
    for r in runs:
        assert r.info["two_thread_steps"] > 0
        assert not _same(alone, r, loop.traces)


@pytest.mark.parametrize("lane", [0, 1])
def test_an_fmu_failing_mid_run_fails_the_same_on_either_thread(lane):
    d = teleop_diagram(design("teleop_phantom"), fmu_dir=fmu_dir())
    # a wall this stiff makes the slave's integration blow up when it meets it (t = 0.394 s
    # on this path), long after the timed steps
    d.blocks["slave"].parameters["k_w"] = 1e8
    split = {n: int(n == "slave") if lane else int(n != "slave") for n in SPLITS[0]}
    texts = []
    for kwargs in ({"threads": 1}, {"threads": 2, "split": split}):
        with pytest.raises(UserError) as exc:
            kernel.simulate(d, DURATION, **kwargs)
        texts.append(str(exc.value))
    assert texts[0] == texts[1]
    # the slave's own log message, from the thread that stepped it
    assert "slave: doStep returned status 3 at t = 0.394" in texts[0]
    assert "the state became non-finite" in texts[0]


@pytest.fixture(scope="module")
def mixers(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pythonfmu")
    return (_pythonfmu(tmp, "pythonfmu", "Mixer", MIXER2),
            _pythonfmu(tmp, "pythonfmu3", "Mixer3", MIXER3))


@pytest.mark.parametrize("fmi, parameters, reason", [
    (0, {"fail_at": 0.2}, None),                      # fmi2DoStep raises: Error
    (0, {"stop_at": 0.2}, "discarded"),               # fmi2Discard
    (1, {"stop_at": 0.2}, "terminateSimulation"),     # FMI 3 terminateSimulation
])
def test_an_fmu_that_fails_or_ends_the_run_mid_run(mixers, fmi, parameters, reason):
    d = _mixer_pair(mixers[fmi], parameters)
    runs = []
    for kwargs in ({"threads": 1}, {"threads": 2, "split": {"a": 1, "b": 0}},
                   {"threads": 2, "split": {"a": 0, "b": 1}}):
        try:
            runs.append(kernel.simulate(d, 0.5, **kwargs))
        except UserError as exc:
            runs.append(str(exc))
    if reason is None:
        assert all(isinstance(r, str) for r in runs) and len(set(runs)) == 1, runs
        assert "a: doStep returned status" in runs[0] and "t = 0.2" in runs[0], runs[0]
        return
    one = runs[0]
    assert one.info["stopped"]["block"] == "a" and reason in one.info["stopped"]["reason"]
    assert one.info["steps"] in (200, 201)
    for two in runs[1:]:
        assert two.info["threads"] == 2 and two.info["two_thread_steps"] > 0
        assert two.info["stopped"] == one.info["stopped"]
        assert two.info["steps"] == one.info["steps"]
        assert not _same(one, two, d.traces)


@pytest.mark.parametrize("threads, split, match", [
    (3, None, r"threads: expected 1 or 2 \(or None for the default, 1\), found 3"),
    (True, None, "threads: expected 1 or 2"),
    ("2", None, "threads: expected 1 or 2"),
    (2, {"master": 1}, r"split: expected a dict of every FMU block \['master'"),
    (2, dict(SPLITS[0], master=2), "to 0 or 1, found"),
])
def test_bad_threads_or_split_name_the_argument(loop, threads, split, match):
    with pytest.raises(UserError, match=match):
        kernel.simulate(loop, 0.01, threads=threads, split=split)


def test_one_thread_when_there_is_one_fmu_or_one_cpu(monkeypatch):
    assert kernel.check_threads(2, 1) == 1
    assert kernel.check_threads(None, 7) == kernel.DEFAULT_THREADS
    monkeypatch.setattr(kernel.os, "sched_getaffinity", lambda pid: {0})
    assert kernel.check_threads(2, 7) == 1


def test_cosim_command_threads_option(tmp_path, capsys):
    import json

    from toolbox.cli import main

    path = _hand_archive(tmp_path / "hand.ssp")      # 2 FMUs, 150 steps
    for n in (1, 2):
        assert main(["cosim", str(path), "--threads", str(n), "--out", str(tmp_path / f"{n}")]) == 0
        summary = json.loads((tmp_path / f"{n}/hand/summary.json").read_text())
        assert summary["threads"] == n and summary["steps"] == 150
    assert (tmp_path / "1/hand/traces.csv").read_bytes() == \
        (tmp_path / "2/hand/traces.csv").read_bytes()
    capsys.readouterr()
    assert main(["cosim", str(path), "--threads", "2", "--master", "fmpy",
                 "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [("tics: error: --threads: the fmpy master runs on one thread; expected no "
                    "--threads with --master fmpy, found --threads 2")]
