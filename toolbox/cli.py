"""The ``tics`` command line (also ``python -m toolbox``).

Contract (docs/design.md, "Command-line contract"): exit 0 on success; exit 2 with a one-line
message naming the file/field and what was expected for a user error, without a traceback;
``--json`` prints machine-readable output where a command has a result; ``--out DIR`` where
it writes files. Every argument's help gives its unit and default.
"""

import argparse
import importlib
import sys

from toolbox.errors import UserError

#: what ``tics --help`` says tics does: one plain sentence
DESCRIPTION = ("tics predicts, co-simulates, synthesizes filters against and diagnoses the "
               "noise that encoder quantization puts into a robot's positions, velocities, "
               "accelerations and forces.")

#: help of a DESIGN argument
DESIGN_HELP = "design: a TOML file or the name of a bundled design (e.g. phantom_premium)"

#: command -> "module:function" that runs it with the parsed arguments
HANDLERS = {
    "predict": "toolbox.commands.predict:run",
    "figures": "toolbox.commands.figures:run",
    "fmu": "toolbox.commands.fmu:run",
    "cosim": "toolbox.commands.cosim:run",
    "export-ssp": "toolbox.commands.export_ssp:run",
    "synthesize": "toolbox.commands.synthesize:run",
    "diagnose": "toolbox.commands.diagnose:run",
    "bench": "toolbox.commands.bench:run",
    "demo": "toolbox.commands.demo:run",
    "sweep": "toolbox.commands.sweep:run",
}


def build_parser():
    p = argparse.ArgumentParser(prog="tics", description=DESCRIPTION)
    p.add_argument("--version", action="version", version="tics 0.1.0")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    c = sub.add_parser("predict", help="worst-case bounds and PQN sigmas for a design")
    c.add_argument("design", help=DESIGN_HELP)
    c.add_argument("--at", metavar="Q1,Q2,..",
                   help="configuration, one value per joint in rad or m (default: the design's "
                        "analysis.configuration)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")

    c = sub.add_parser("figures", help="reproduce the paper's figures and tables (corrected)")
    c.add_argument("--out", default="out/figures", metavar="DIR",
                   help="folder for the PNG and CSV files (default: out/figures)")

    c = sub.add_parser("fmu", help="FMU tools")
    fs = c.add_subparsers(dest="fmu_command", metavar="SUBCOMMAND")
    b = fs.add_parser("build", help="build FMUs")
    b.add_argument("models", nargs="*", metavar="MODEL",
                   help="FMU models to build (default: every bundled model)")
    b.add_argument("--fmi", choices=["2", "3"], default="2",
                   help="FMI version of the FMUs (default: 2)")
    b.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: fmus/ in the build cache, $TICS_CACHE_DIR)")
    v = fs.add_parser("validate", help="check FMU files")
    v.add_argument("fmus", nargs="+", metavar="FMU", help="FMU files to check with fmpy")

    c = sub.add_parser("cosim", help="run a design's co-simulation, or an SSP archive")
    c.add_argument("design", help="design TOML path or name of a bundled design, or an SSP 1.0 "
                                  "archive FILE.ssp (ours or another tool's)")
    c.add_argument("--duration", type=float, metavar="S",
                   help="simulated time per run [s] (default: the design's cosim.duration_s, "
                        "or the archive's stop time)")
    c.add_argument("--ordering", choices=["jacobi", "jacobi-refresh", "gauss-seidel"],
                   help="master ordering rule (default: the design's [cosim] ordering, "
                        "else jacobi); see docs/cosim.md")
    c.add_argument("--master", choices=["kernel", "fmpy"], default="kernel",
                   help="master running FILE.ssp: the compiled kernel (default: kernel) or the "
                        "fmpy reference master (which also carries String signals)")
    c.add_argument("--threads", type=int, choices=[1, 2], default=None,
                   help="threads of the kernel stepping the FMUs within each step (default: 1; "
                        "2 takes a second core where the process may use two CPUs and the "
                        "diagram has two FMUs); the traces are the same bits; see "
                        "docs/cosim.md, \"Speed\"")
    c.add_argument("--out", default="out/cosim", metavar="DIR",
                   help="folder for traces, plots and summary.json (default: out/cosim)")

    c = sub.add_parser("export-ssp", help="write the loop as an SSP 1.0 archive")
    c.add_argument("design", help=DESIGN_HELP)
    c.add_argument("--out", required=True, metavar="FILE.ssp",
                   help="the archive to write (required)")

    c = sub.add_parser("synthesize", help="solve for filter/coupling parameters")
    c.add_argument("design", help=DESIGN_HELP)
    c.add_argument("--out", default="out/synthesis", metavar="DIR",
                   help="folder for the design TOML, report.md and FMU (default: out/synthesis)")
    importlib.import_module("toolbox.commands.synthesize").add_arguments(c)

    c = sub.add_parser("diagnose", help="diagnose measured logs (one or more runs) against "
                                        "a design")
    importlib.import_module("toolbox.commands.diagnose").add_arguments(c)

    c = sub.add_parser("bench", help="benchmarks against the peer, medians and ratios")
    c.add_argument("what", choices=["predict", "cosim", "synthesize", "diagnose"],
                   help="the benchmark to run")
    c.add_argument("--json", action="store_true", help="print the result as JSON")

    c = sub.add_parser("demo", help="the main study; writes DIR/report.html")
    c.add_argument("--out", default="out/demo", metavar="DIR",
                   help="folder for report.html and its files (default: out/demo)")

    c = sub.add_parser("sweep", help="parameter studies and Monte Carlo")
    importlib.import_module("toolbox.commands.sweep").add_arguments(c)
    return p


def _handler(command):
    module, func = HANDLERS[command].split(":")
    return getattr(importlib.import_module(module), func)


#: commands whose ``--out`` is a folder of outputs that belong together: each run is recorded
#: in ``DIR/tics-run.json`` (complete or not; an older run's files removed on success)
RECORDED = ("cosim", "synthesize", "diagnose", "figures", "demo")


def _run(args):
    handler = _handler(args.command)
    if args.command not in RECORDED or not getattr(args, "out", None):
        return handler(args)
    from toolbox.io import run_record

    with run_record(args.out, f"tics {args.command}"):
        return handler(args)


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    try:
        result = _run(args)
    except UserError as exc:
        print(f"tics: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader (e.g. `| head`) went away; nothing more to say
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("tics: interrupted", file=sys.stderr)
        return 130
    return 0 if result is None else int(result)


if __name__ == "__main__":
    sys.exit(main())
