"""`tics predict` end to end: text and JSON output, exit codes, and the numbers against
independent closed forms (first-order H2/l1 norms and a numpy Jacobian).

The command runs in this process (`toolbox.cli.main`, what the console script calls), so
that each case does not pay for a new interpreter importing the numerical stack; a real
`tics` process with bad input is tested in tests/test_fuzz_designs.py."""

import contextlib
import io
import json
import types

import numpy as np
import pytest

from tests.test_operational_space import fk_phantom, num_jacobian
from toolbox.cli import main


def tics(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:          # argparse's usage errors
            code = exc.code
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def test_predict_phantom_json_matches_closed_forms():
    r = tics("predict", "phantom_premium", "--at", "0.1,0.2,0.3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    q = np.array([0.1, 0.2, 0.3])
    J = num_jacobian(fk_phantom, q)
    delta = 1.25e-4
    sx = np.sqrt((J**2).sum(axis=1) * delta**2 / 12)
    bx = np.abs(J).sum(axis=1) * delta / 2
    T = 1e-3
    a = np.exp(-2 * np.pi * 50 * T)
    h2 = (1 - a) / T * np.sqrt(2 / (1 + a))
    l1 = 2 * (1 - a) / T
    for j, c in enumerate(out["coordinates"]):
        assert c["name"] == "xyz"[j]
        assert c["position"]["sigma"] == pytest.approx(sx[j], rel=1e-7)
        assert c["position"]["bound"] == pytest.approx(bx[j], rel=1e-7)
        v1 = next(d for d in c["derivatives"] if d["filter"] == "velocity_lp1")
        assert v1["sigma"] == pytest.approx(h2 * sx[j], rel=1e-7)
        assert v1["bound"] == pytest.approx(l1 * bx[j], rel=1e-6)
        assert v1["unit"] == "m/s"
    assert out["pqn"]["checked"] is False
    assert out["linearization"]["valid"] is True


def test_predict_text_lists_every_coordinate_and_filter():
    r = tics("predict", "prr_example")
    assert r.returncode == 0, r.stderr
    for word in ("x:", "y:", "velocity_lp1", "velocity_lp2", "acceleration_lp2", "bound",
                 "sigma", "linearization valid"):
        assert word in r.stdout


@pytest.mark.parametrize("args, words", [
    (("predict", "no_such_design"), ["no_such_design", "bundled designs"]),
    (("predict", "phantom_premium", "--at", "0,0"), ["--at", "3 joints", "found 2"]),
    (("predict", "phantom_premium", "--at", "a,b,c"), ["--at", "numbers"]),
])
def test_user_errors_exit_2_with_one_line(args, words):
    r = tics(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    for w in words:
        assert w in r.stderr


def test_bad_design_file_names_file_and_key(tmp_path):
    p = tmp_path / "d.toml"
    src = (__import__("toolbox.design", fromlist=["DESIGNS_DIR"]).DESIGNS_DIR
           / "phantom_premium.toml").read_text()
    p.write_text(src.replace("rate_hz = 1000.0", "rate_hz = -5.0"))
    r = tics("predict", str(p))
    assert r.returncode == 2
    assert str(p) in r.stderr and "sampling.rate_hz" in r.stderr


def test_pqn_verdict_reported_for_commensurate_experiment():
    r = tics("predict", "phantom_experiment", "--json")
    assert r.returncode == 0, r.stderr
    pqn = json.loads(r.stdout)["pqn"]
    assert pqn["checked"] is True and pqn["valid"] is False
    assert any("400" in reason for reason in pqn["reasons"])
