"""``tics sweep DESIGN --vary KEY=VALUES ... [--out DIR] [--scheduler ADDRESS] [--json]``.

Parameter studies and Monte Carlo over a design; see ``docs/sweeps.md``. Exit 0 when the sweep
finished (failed points are recorded in the table, and counted on stderr), 2 for a user error
found before any point runs.
"""

import json
import sys

from toolbox.commands.flags import flag_errors
from toolbox.sweep.evaluate import EVALUATIONS, MC_RUNS


def add_arguments(parser):
    """Add the ``sweep`` options to its argparse sub-parser."""
    parser.add_argument("design", help="design: a TOML file or the name of a bundled design "
                                       "(e.g. phantom_premium)")
    parser.add_argument(
        "--vary", action="append", default=None, metavar="KEY=VALUES",
        help="a dotted key into the design's tables (filters[0].cutoff_hz, "
             "analysis.configuration[1], sampling.rate_hz, ..., or seed) and its values: "
             "start:stop:n, log:start:stop:n or a,b,c; repeat for a cartesian product "
             "(default: none, the design alone)")
    parser.add_argument("--out", default="out/sweep", metavar="DIR",
                        help="folder for sweep.csv, journal.jsonl and sweep.json "
                             "(default: out/sweep)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on a Dask distributed cluster: scheduler address "
                             "(tcp://host:8786) or scheduler file (default: local processes)")
    parser.add_argument("--workers", type=int,
                        help="local worker processes (default: the number of CPUs)")
    parser.add_argument("--evaluate", choices=EVALUATIONS, default="predict",
                        help="what each point computes (default: predict)")
    parser.add_argument("--mc-runs", type=int, default=MC_RUNS,
                        help=f"Monte Carlo runs per point (default {MC_RUNS})")
    parser.add_argument("--mc-duration", type=float, metavar="S",
                        help="Monte Carlo run length [s] (default: the trajectory's)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--resume", dest="resume", action="store_true", default=True,
                       help="keep the journal's finished points, run the missing ones "
                            "(default)")
    group.add_argument("--fresh", dest="resume", action="store_false",
                       help="discard the journal and run every point")
    parser.add_argument("--retry-failed", action="store_true",
                        help="on resume, run again the points recorded as failed")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def format_text(s):
    lines = [f"sweep of {s.design}: {s.points} points ({s.ran} run, {s.reused} from the "
             f"journal) on {s.executor} in {s.elapsed_s:.1f} s",
             f"  {s.ok} ok, {s.failed} failed; {s.rows} rows in {s.table}"]
    for f in s.failures[:5]:
        values = ", ".join(f"{k} = {v!r}" for k, v in f["values"].items())
        lines.append(f"  failed point {f['point']} ({values}): {f['error']}")
    if s.failed > 5:
        lines.append(f"  ... {s.failed - 5} more failed points in the table (status = failed)")
    return "\n".join(lines)


#: the sweep library's parameters that are this command's flags (commands/flags.py)
SWEEP_PARAMETERS = ("vary", "evaluate", "mc_runs", "mc_duration_s", "workers", "scheduler",
                    "out")


def run(args):
    with flag_errors(SWEEP_PARAMETERS):
        return _run(args)


def _run(args):
    from toolbox.sweep.runner import run_sweep

    summary = run_sweep(
        args.design, args.vary, out=args.out, scheduler=getattr(args, "scheduler", None),
        workers=getattr(args, "workers", None), evaluate=getattr(args, "evaluate", "predict"),
        resume=getattr(args, "resume", True), retry_failed=getattr(args, "retry_failed", False),
        mc_runs=getattr(args, "mc_runs", MC_RUNS), mc_duration_s=getattr(args, "mc_duration", None))
    if getattr(args, "json", False):
        print(json.dumps(summary.to_dict(), indent=2))
    else:
        print(format_text(summary))
    if summary.failed:
        print(f"tics sweep: {summary.failed} of {summary.points} points failed; see the "
              f"status and error columns of {summary.table}", file=sys.stderr)
