"""The user guide shows real output: its transcripts rerun and give the printed numbers.

A transcript is a fenced block whose first line starts with ``$ ``: each ``$`` line is a
command (``tics`` and ``python`` run with this interpreter, from the repository root) and the
lines up to the next ``$`` are its output. Output lines containing ``...`` are elisions. Every
other expected line must appear, in order, in the real output with the same words and numbers
equal within the block's tolerance.
"""

import contextlib
import io
import math
import os
import re
import runpy
import shlex
import sys
from pathlib import Path

import pytest

from toolbox.cli import main

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
GUIDE = ["index.md", "predict.md", "figures.md", "synthesis.md", "benchmarks.md", "design.md"]
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
# Printed numbers carry 4 to 17 significant digits; 1e-6 accepts last-digit differences of
# another BLAS/LAPACK in the well-conditioned results and nothing a code change would cause.
RTOL = 1e-6
# The controller-canonical Lyapunov route is the ill-conditioned case the page demonstrates
# (scipy warns rcond ~ 1e-19): its digits beyond the shown 3.7e-3 error depend on LAPACK's
# rounding. 1e-4 still pins the error to 3.7e-3 +- 0.01e-3.
RTOL_LINE = {"canonical lyapunov:": 1e-4}


def transcripts(page):
    """(commands, expected lines) of each transcript block in ``docs/<page>``."""
    blocks = re.findall(r"^```\n(.*?)^```", (DOCS / page).read_text(), re.M | re.S)
    out = []
    for block in blocks:
        lines = block.splitlines()
        if not lines or not lines[0].startswith("$ "):
            continue
        steps = []
        for ln in lines:
            if ln.startswith("$ "):
                steps.append((ln[2:], []))
            else:
                steps[-1][1].append(ln)
        out.extend(steps)
    return out


def in_process(words):
    """Run ``tics ARGS`` (the console script's ``main``) or ``python SCRIPT ARGS`` in this
    process, from the repository root: ``(exit code, stdout, stderr)``. A new interpreter
    per transcript line would mostly time the import of the numerical stack."""
    out, err = io.StringIO(), io.StringIO()
    cwd, argv = os.getcwd(), sys.argv
    os.chdir(ROOT)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                if words[0] == "tics":
                    code = main(words[1:])
                else:
                    sys.argv = words[1:]
                    runpy.run_path(words[1], run_name="__main__")
                    code = 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(cwd)
        sys.argv = argv
    return code, out.getvalue(), err.getvalue()


def run_command(cmd):
    words = shlex.split(cmd)
    assert words[0] in ("tics", "python"), cmd
    code, stdout, stderr = in_process(words)
    assert code == 0, f"{cmd}: exit {code}\n{stderr[-2000:]}"
    return stdout.splitlines()


def same_line(expected, actual):
    if NUMBER.sub("#", expected).split() != NUMBER.sub("#", actual).split():
        return False
    rtol = next((t for k, t in RTOL_LINE.items() if expected.lstrip().startswith(k)), RTOL)
    return all(math.isclose(float(e), float(a), rel_tol=rtol, abs_tol=0.0)
               for e, a in zip(NUMBER.findall(expected), NUMBER.findall(actual)))


def assert_output_matches(cmd, expected, actual):
    i = 0
    for line in expected:
        if "..." in line or not line.strip():
            continue
        while i < len(actual) and not same_line(line, actual[i]):
            i += 1
        assert i < len(actual), f"{cmd}: expected line not found (in order):\n{line}"
        i += 1


PREDICT = transcripts("predict.md")


def test_predict_page_has_transcripts():
    cmds = [c for c, _ in PREDICT]
    assert len(cmds) >= 6, cmds  # tics predict x2, four examples


@pytest.mark.parametrize("cmd,expected", PREDICT, ids=[c for c, _ in PREDICT])
def test_predict_page_output_is_real(cmd, expected):
    assert_output_matches(cmd, expected, run_command(cmd))


def test_same_line_rejects_a_changed_number():
    assert same_line("sigma 0.002196 m/s", "sigma 0.002196 m/s")
    assert not same_line("sigma 0.002196 m/s", "sigma 0.002197 m/s")
    assert not same_line("sigma 0.002196 m/s", "sigma 0.002196 rad/s")


def test_synthesis_page_examples_are_real(tmp_path):
    page = (DOCS / "synthesis.md").read_text()
    out = tmp_path / "x"
    code, stdout, stderr = in_process(
        ["tics", "synthesize", "phantom_premium", "--bandwidth-hz", "20", "--max-delay-s",
         "0.02", "--out", str(out)])
    assert code == 0, stderr[-2000:]
    summary, wrote = stdout.splitlines()[:2]
    assert summary in page
    assert wrote.replace(str(out), "/tmp/x") in page          # names the filter FMU too
    report = (out / "report.md").read_text().splitlines()
    table = [ln for ln in report if ln.startswith("| ") and "optimal" in ln]
    assert len(table) == 4 and all(ln in page for ln in table)

    bad = tmp_path / "infeasible"
    code, _, stderr = in_process(
        ["tics", "synthesize", "phantom_premium", "--objective", "delay", "--bandwidth-hz",
         "20", "--max-noise", "0.0002", "--out", str(bad)])
    assert code == 2
    message = stderr.strip().replace(str(bad), "/tmp/infeasible")
    assert message in page
    conflicts = [ln for ln in (bad / "report.md").read_text().splitlines()
                 if ln.startswith("| bandwidth") or ln.startswith("| noise")]
    assert len(conflicts) == 2 and all(ln in page for ln in conflicts)


@pytest.mark.parametrize("page", GUIDE)
def test_relative_links_resolve(page):
    text = (DOCS / page).read_text()
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    missing = [ln for ln in links if "://" not in ln and not (DOCS / ln).exists()]
    assert missing == []
