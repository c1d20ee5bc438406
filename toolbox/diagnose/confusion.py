"""Confusion matrix of the diagnosis over seeded hidden-effect logs from both generators.

Run ``python -m toolbox.diagnose.confusion [N_SEEDS] [--generator first|independent|both]
[--hidden NAME,NAME] [--first-seed S]`` (one log: ``1 --hidden NAME --first-seed S``); it
prints, per generator, a Markdown table (rows: hidden effect,
columns: the named causes, joined by ``+`` in the order they were added) and the share of
logs diagnosed right: the set of named causes equals the hidden set (``none`` for none),
with no named cause outside it (``unexplained`` is allowed, and counted as not right).
"""

import argparse
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from toolbox.diagnose import generate_independent as second
from toolbox.diagnose.diagnosis import diagnose
from toolbox.diagnose.generate import (ENCODER_CAUSES, OUTSIDE_CATALOG, PLANT_CAUSES, SCENARIOS,
                                       expected_causes, write_log)

HIDDEN_FIRST = ENCODER_CAUSES + PLANT_CAUSES + OUTSIDE_CATALOG + tuple(SCENARIOS)
HIDDEN_SECOND = tuple(second.HIDDEN)
DESIGNS = ("prr_example", "phantom_premium")


def named_causes(diag):
    """The causes a diagnosis names, in order (``none`` when it names nothing)."""
    names = [c["cause"] for c in diag.causes if c["cause"] != "unexplained"]
    if not names:
        return ("unexplained",) if diag.cause == "unexplained" else ("none",)
    return tuple(names)


def verdict(named, expected, outside=False):
    """"right", "unexplained" (conservative: nothing wrong named, but not the answer) or
    "wrong" (a cause outside the hidden set is named). For an effect outside the catalog
    (``outside``) the right answer is ``unexplained``."""
    named_set = set(named) - {"none", "unexplained"}
    if not named_set <= set(expected):
        return "wrong"
    if outside:
        return "right" if named == ("unexplained",) else "unexplained"
    if named_set == set(expected) and named != ("unexplained",):
        return "right"
    return "unexplained"


def _run_first(hidden, seed, tmp, duration):
    path = Path(tmp) / f"first_{hidden}_{seed}.csv"
    design, _ = write_log(path, hidden, seed, design=DESIGNS[seed % 2], duration=duration)
    return diagnose(path, design), expected_causes(hidden)


def _run_second(hidden, seed, tmp, duration):
    path = Path(tmp) / f"second_{hidden}_{seed}.csv"
    design, truth = second.write(path, hidden, seed)
    return diagnose(path, design), truth["expected"]


def confusion_matrix(n_seeds=20, generator="first", hidden=None, duration=6.0,
                     first_seed=1000, progress=None):
    """Diagnose ``n_seeds`` generated logs per hidden effect.

    Seeds start at ``first_seed`` so that the matrix is not computed on the seeds the tests
    use; the first generator alternates ``prr_example`` (even seeds) and
    ``phantom_premium`` (odd), the independent one draws its own design, motion and length.

    Returns
    -------
    dict
        hidden effect -> (Counter of named-cause tuples, Counter of verdicts).
    """
    run = _run_first if generator == "first" else _run_second
    hidden = hidden or (HIDDEN_FIRST if generator == "first" else HIDDEN_SECOND)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for h in hidden:
            named, verdicts = Counter(), Counter()
            for s in range(first_seed, first_seed + n_seeds):
                diag, expected = run(h, s, tmp, duration)
                key = named_causes(diag)
                named[key] += 1
                verdicts[verdict(key, expected, h in OUTSIDE_CATALOG)] += 1
            out[h] = (named, verdicts)
            if progress:
                progress(h, named, verdicts)
    return out


def markdown(matrix):
    """Rows: hidden effect; columns: right / unexplained / wrong and what was named."""
    lines = ["| hidden | right | unexplained | wrong | named (count) |", "|---|---|---|---|---|"]
    tot = Counter()
    for h, (named, verdicts) in matrix.items():
        tot.update(verdicts)
        what = ", ".join(f"{'+'.join(k)} {v}" for k, v in named.most_common())
        lines.append(f"| {h} | {verdicts['right']} | {verdicts['unexplained'] or '.'} | "
                     f"{verdicts['wrong'] or '.'} | {what} |")
    n = sum(tot.values())
    lines.append(f"| **all** | {tot['right']} / {n} ({100 * tot['right'] / max(n, 1):.1f} %) | "
                 f"{tot['unexplained']} | {tot['wrong']} | |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m toolbox.diagnose.confusion")
    parser.add_argument("n_seeds", nargs="?", type=int, default=20)
    parser.add_argument("--generator", choices=("first", "independent", "both"),
                        default="both")
    parser.add_argument("--hidden", help="comma-separated hidden effects (default: all)")
    parser.add_argument("--first-seed", type=int, default=1000,
                        help="seed of the first log of every hidden effect (default: 1000)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    gens = ("first", "independent") if args.generator == "both" else (args.generator,)
    for gen in gens:
        t0 = time.perf_counter()
        hidden = args.hidden.split(",") if args.hidden else None

        def progress(h, named, verdicts):
            print(f"  {gen} {h}: {dict(verdicts)} {dict(named)}", file=sys.stderr, flush=True)

        m = confusion_matrix(args.n_seeds, gen, hidden, first_seed=args.first_seed,
                             progress=progress)
        print(f"\n### {gen} generator\n")
        print(markdown(m))
        print(f"\n{args.n_seeds} seeds per hidden effect from {args.first_seed}, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
