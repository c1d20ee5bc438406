"""``--vary`` parsing, key checks against a design, and the command line's user errors.

Nothing here runs a point: every error must be found before the executor starts.
"""

import argparse
import copy
import hashlib
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolbox import cli
from toolbox.commands.sweep import add_arguments
from toolbox.design import load_design_dict
from toolbox.errors import UserError
from toolbox.sweep.points import build_points, design_hash, resolve_varies
from toolbox.sweep.spec import parse_key, parse_vary


# ----------------------------------------------------------------------------- syntax
def test_keys_split_into_names_and_indices():
    assert parse_key("filters[0].cutoff_hz") == ("filters", 0, "cutoff_hz")
    assert parse_key("analysis.configuration[1]") == ("analysis", "configuration", 1)
    assert parse_key("robot.parameters.l_m") == ("robot", "parameters", "l_m")
    assert parse_key("seed") == ("seed",)


def test_linear_log_and_list_values():
    assert parse_vary("sampling.rate_hz=500:1500:3").values == (500.0, 1000.0, 1500.0)
    v = parse_vary("filters[0].cutoff_hz=log:1:1000:4").values
    # endpoints as written, interior points 10 and 100 up to geomspace's rounding
    assert v[0] == 1.0 and v[-1] == 1000.0
    assert v[1] == pytest.approx(10.0, rel=1e-14) and v[2] == pytest.approx(100.0, rel=1e-14)
    assert parse_vary("filters[0].discretization=matched,tustin").values == ("matched", "tustin")
    assert parse_vary("seed=0:4:5").values == (0, 1, 2, 3, 4)
    assert all(type(s) is int for s in parse_vary("seed=0:4:5").values)


@settings(max_examples=60, deadline=None)
@given(start=st.integers(-10**6, 10**6), stop=st.integers(-10**6, 10**6),
       n=st.integers(2, 50))
def test_linear_range_has_n_values_and_exact_endpoints(start, stop, n):
    start, stop = start / 1000, stop / 1000      # values as a user types them: 12.345
    if start == stop:
        return
    values = parse_vary(f"sampling.rate_hz={start!r}:{stop!r}:{n}").values
    assert len(values) == n
    assert values[0] == start and values[-1] == stop
    # linspace computes start + k * step: a few ulps of the larger endpoint per value
    np.testing.assert_allclose(np.diff(values), (stop - start) / (n - 1), rtol=0,
                               atol=1e-13 * max(abs(start), abs(stop)))


@settings(max_examples=40, deadline=None)
@given(lo=st.integers(0, 20), steps=st.integers(1, 20), n_per=st.integers(1, 3))
def test_integer_key_stays_integer(lo, steps, n_per):
    # A range whose step is a whole number gives integers; any other step is refused.
    raw, path = load_design_dict("prr_example")
    hi = lo + steps * n_per
    text = f"filters[0].lowpass_order={lo}:{hi}:{steps + 1}"
    (vary,) = resolve_varies(raw, path, [parse_vary(text)])
    assert vary.values == tuple(range(lo, hi + 1, n_per))
    assert all(type(v) is int for v in vary.values)


def test_errors_carry_the_parameter_and_key_the_command_maps_to_its_flag():
    # the command maps by the error's parameter, not by parsing its text
    with pytest.raises(UserError) as err:
        parse_vary("filters[0].cutoff_hz=10:1:0")
    e = err.value
    assert (e.parameter, e.key) == ("vary", "filters[0].cutoff_hz")
    assert str(e).startswith("vary filters[0].cutoff_hz: expected a count n")
    assert str(e.for_flag({"vary": "--vary"})) == "--vary " + str(e)[len("vary "):]


@pytest.mark.parametrize("text, words", [
    ("cutoff", ["KEY=VALUES"]),
    ("filters[0].cutoff_hz=1:2", ["start:stop:n"]),
    ("filters[0].cutoff_hz=1:2:x", ["integer count"]),
    ("filters[0].cutoff_hz=1:2:0", ["count n in 1..100000"]),
    ("filters[0].cutoff_hz=a:2:3", ["number for start"]),
    ("filters[0].cutoff_hz=log:0:10:3", ["log spacing", "start > 0"]),
    ("filters[0].cutoff_hz=", ["expected values"]),
    ("filters[0].cutoff_hz=1,,2", ["empty item"]),
    ("filters[0].cutoff_hz=1,1", ["distinct"]),
    ("filters[0].cutoff_hz=nan", ["finite"]),
    ("filters[-1].cutoff_hz=1", ["dotted key"]),
    ("filters[0]..cutoff_hz=1", ["dotted key"]),
    ("seed=0.5,1", ["integer"]),
    ("seed=-1,2", ["non-negative"]),
])
def test_bad_syntax_names_the_key(text, words):
    with pytest.raises(UserError) as info:
        parse_vary(text)
    msg = str(info.value)
    assert msg.startswith("vary")   # the library names its parameter; tics maps it to --vary
    for w in words:
        assert w in msg


# ----------------------------------------------------------------------------- keys vs design
@pytest.mark.parametrize("text, words", [
    ("filters[9].cutoff_hz=1,2", ["filters has 3 entries", "index 9"]),
    ("filters[0].cutof_hz=1,2", ["filters[0].cutof_hz", "unknown key", "cutoff_hz"]),
    ("sampling.rate=1,2", ["sampling.rate", "rate_hz"]),
    ("foo.bar=1,2", ["no key 'foo'", "sampling"]),
    ("filters.cutoff_hz=1,2", ["array", "filters[i]"]),
    ("analysis.configuration=1,2", ["array", "analysis.configuration[0]"]),
    ("robot.parameters.l2_m=1,2", ["no key 'l2_m'", "l_m"]),
    ("filters[0].lowpass_order=1:4:7", ["integer key", "1.5"]),
    ("filters[0].kind=1,2", ["string key"]),
    ("filters[0].cutoff_hz=low,high", ["number key"]),
    ("joints[0].resolution_rad=1e-3,2e-3", ["prismatic", "resolution_m"]),
])
def test_unknown_or_mistyped_keys_refused(text, words):
    raw, path = load_design_dict("prr_example")
    with pytest.raises(UserError) as info:
        resolve_varies(raw, path, [parse_vary(text)])
    for w in words:
        assert w in str(info.value)


def test_optional_key_absent_from_design_can_vary():
    raw, path = load_design_dict("prr_example")
    assert "discretization" not in raw["filters"][0]
    (vary,) = resolve_varies(raw, path, [parse_vary("filters[0].discretization=matched,tustin")])
    assert vary.values == ("matched", "tustin")


def test_points_are_the_row_major_product_with_stable_hashes():
    raw, path = load_design_dict("prr_example")
    base = copy.deepcopy(raw)
    varies = resolve_varies(raw, path, [parse_vary("filters[0].cutoff_hz=10,20,30"),
                                        parse_vary("analysis.configuration[2]=0.5,1.5")])
    points = build_points(raw, path, varies)
    assert raw == base                      # the base tables are not modified
    assert [tuple(p.values.values()) for p in points] == [
        (10.0, 0.5), (10.0, 1.5), (20.0, 0.5), (20.0, 1.5), (30.0, 0.5), (30.0, 1.5)]
    p = points[3]
    assert p.raw["filters"][0]["cutoff_hz"] == 20.0
    assert p.raw["analysis"]["configuration"][2] == 1.5
    assert p.raw["filters"][1]["cutoff_hz"] == 50.0      # the other filters keep theirs
    # Independent hash: sha256 of key-sorted compact JSON of the same tables built by hand.
    by_hand = copy.deepcopy(base)
    by_hand["filters"][0]["cutoff_hz"] = 20.0
    by_hand["analysis"]["configuration"][2] = 1.5
    text = json.dumps(by_hand, sort_keys=True, separators=(",", ":"))
    assert p.design_hash == hashlib.sha256(text.encode()).hexdigest()
    assert len({q.design_hash for q in points}) == len(points)
    assert design_hash(copy.deepcopy(p.raw)) == p.design_hash


# ----------------------------------------------------------------------------- command line
def _cli_error(capsys, *argv):
    code = cli.main(["sweep", *argv])
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize("vary, words", [
    ("filters[0].cutoff_hz=1:2", ["--vary filters[0].cutoff_hz", "start:stop:n"]),
    ("filters[0].cutof_hz=10:20:3", ["--vary filters[0].cutof_hz", "unknown key"]),
    ("filters[7].cutoff_hz=10:20:3", ["--vary filters[7].cutoff_hz", "3 entries"]),
    ("seed=1,2", ["--vary seed", "montecarlo"]),
])
def test_cli_bad_vary_exits_2_with_one_line(capsys, tmp_path, vary, words):
    code, err = _cli_error(capsys, "prr_example", "--vary", vary, "--out", str(tmp_path))
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("tics: error: ")
    for w in words:
        assert w in err
    assert not (tmp_path / "journal.jsonl").exists()     # refused before any point ran


def test_cli_without_vary_exits_2(capsys, tmp_path):
    code, err = _cli_error(capsys, "prr_example", "--out", str(tmp_path))
    assert code == 2 and "--vary" in err and len(err.splitlines()) == 1


def test_cli_unknown_design_exits_2(capsys, tmp_path):
    code, err = _cli_error(capsys, "no_such_design", "--vary", "sampling.rate_hz=1,2",
                           "--out", str(tmp_path))
    assert code == 2 and "no_such_design" in err


def test_add_arguments_full_option_list():
    p = argparse.ArgumentParser()
    add_arguments(p)
    a = p.parse_args(["prr_example", "--vary", "seed=0:9:10", "--vary", "sampling.rate_hz=1,2",
                      "--out", "d", "--scheduler", "tcp://h:8786", "--evaluate", "montecarlo",
                      "--mc-runs", "8", "--mc-duration", "2.5", "--fresh", "--retry-failed",
                      "--json"])
    assert a.vary == ["seed=0:9:10", "sampling.rate_hz=1,2"]
    assert (a.out, a.scheduler, a.evaluate, a.mc_runs, a.mc_duration) == (
        "d", "tcp://h:8786", "montecarlo", 8, 2.5)
    assert a.resume is False and a.retry_failed and a.json and a.workers is None
    d = p.parse_args(["prr_example", "--vary", "x=1"])
    assert d.resume is True and d.evaluate == "predict" and d.out == "out/sweep"
    with pytest.raises(SystemExit):
        p.parse_args(["prr_example", "--resume", "--fresh"])


def test_workers_with_scheduler_refused(tmp_path):
    from toolbox.sweep import run_sweep

    with pytest.raises(UserError, match="^workers"):
        run_sweep("prr_example", ["filters[0].cutoff_hz=10,20"], out=tmp_path,
                  scheduler="tcp://127.0.0.1:1", workers=2)


def test_unreachable_scheduler_is_a_user_error(tmp_path, monkeypatch):
    from toolbox.sweep import executor, run_sweep

    # Nothing listens on port 1; one second is enough to be refused on localhost.
    monkeypatch.setattr(executor, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(UserError, match="could not connect"):
        run_sweep("prr_example", ["filters[0].cutoff_hz=10,20"], out=tmp_path,
                  scheduler="tcp://127.0.0.1:1")


def test_montecarlo_needs_a_trajectory(tmp_path):
    from toolbox.sweep import run_sweep

    with pytest.raises(UserError, match=r"\[trajectory\]"):
        run_sweep("prr_example", ["seed=0,1"], out=tmp_path, evaluate="montecarlo")
