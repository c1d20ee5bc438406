"""``tics bench diagnose``: time and peak memory of a diagnosis on a 20000-sample log, per
replay mode.

Each replay mode (docs/diagnosis.md, "Replay modes") runs in a fresh Python process on a
20000-sample log, so that its peak resident memory (``getrusage`` ``ru_maxrss``, the whole
process: interpreter, CasADi, the log and the pipeline) is its own. Reported per mode: the
time to read the log, the time of the whole diagnosis (reading included), the share spent
in replays (forward sensitivities included), and the peak memory. Target: at most 10 s and
300 MB per mode.

Logs: ``reference`` and ``statistics`` a generated 20 s, 1 kHz, 3-joint ``prr_example`` log
(hidden cyclic error; statistics without its references); ``closed_loop`` and ``input`` a
generated 20 s EMPS closed-loop log (hidden Coulomb friction; input-driven without its
setpoint); ``free_response`` the bundled pendulum measurement, 2 s at 10 kHz from t = 60 s.
"""

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from toolbox.resources import bundled

SAMPLES = 20000
TARGET_S = 10.0
TARGET_MB = 300.0
MODES = ("reference", "closed_loop", "input", "free_response", "statistics")
_PENDULUM = bundled("data", "pendulum-freeswing", "SingleDataFreeSwing_1_Dt_0_0001.mat")


class _Timer:
    """Wraps the replay functions to add up the time spent in them."""

    def __init__(self):
        self.total, self.calls = 0.0, 0

    def __enter__(self):
        import toolbox.diagnose.diagnosis as dg
        import toolbox.diagnose.effects as fx
        import toolbox.diagnose.plant_effects as pe

        targets = [(m, name) for m in (pe, dg, fx)
                   for name in ("simulate_closed_loop", "simulate_free_response",
                                "simulate_input_driven", "simulate_encoder",
                                "input_driven_sensitivity", "backlash_position")
                   if hasattr(m, name)]
        # the effect models' own simulations of the log (reference-driven replays)
        targets += [(type(e), "simulate") for e in getattr(fx, "JOINT_EFFECTS", ())
                    if "simulate" in type(e).__dict__]
        self.saved = []
        for owner, name in targets:
            fn = getattr(owner, name)
            self.saved.append((owner, name, fn))
            setattr(owner, name, self._wrap(fn))
        return self

    def _wrap(self, fn):
        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.total += time.perf_counter() - t0
                self.calls += 1
        return timed

    def __exit__(self, *exc):
        for owner, name, fn in self.saved:
            setattr(owner, name, fn)


def write_logs(folder):
    """The benchmark's logs and designs in ``folder``: mode -> (log path, design path)."""
    from toolbox.design import resolve_path
    from toolbox.diagnose.generate import generate_log
    from toolbox.diagnose.log import write_canonical_csv

    folder = Path(folder)
    duration = SAMPLES / 1000.0
    d, t, cols, _ = generate_log("cyclic_error", 7, "prr_example", duration)
    write_canonical_csv(folder / "reference.csv", t, cols)
    write_canonical_csv(folder / "statistics.csv", t,
                        {k: v for k, v in cols.items() if not k.endswith("_ref")})
    d2, t2, cols2, _ = generate_log("coulomb_friction", 7, duration=duration)
    write_canonical_csv(folder / "closed_loop.csv", t2, cols2)
    write_canonical_csv(folder / "input.csv", t2,
                        {k: v for k, v in cols2.items() if not k.endswith("_cmd")})
    # the measured swing, cut to SAMPLES samples by a design on the bundled one
    pendulum = folder / "pendulum_window.toml"
    pendulum.write_text(f'[design]\nname = "pendulum_window"\nbase = '
                        f'"{resolve_path("pendulum").resolve()}"\n[log]\nstart_s = 60.0\n'
                        f'stop_s = {60.0 + (SAMPLES - 0.5) / 10000.0!r}\n')
    return {"reference": (folder / "reference.csv", "prr_example"),
            "statistics": (folder / "statistics.csv", "prr_example"),
            "closed_loop": (folder / "closed_loop.csv", "emps"),
            "input": (folder / "input.csv", "emps"),
            "free_response": (_PENDULUM, str(pendulum))}


def measure(mode, log, design_ref):
    """Diagnose one log in this process; time, replay share and peak memory."""
    from toolbox.diagnose.diagnosis import diagnose
    from toolbox.diagnose.log import load_diagnosis_design, read_log

    design = load_diagnosis_design(design_ref)
    t0 = time.perf_counter()
    log_obj = read_log(log, design)
    read_s = time.perf_counter() - t0
    with _Timer() as tm:
        t0 = time.perf_counter()
        r = diagnose(log, design)
        total = time.perf_counter() - t0
    # ru_maxrss is in kB on Linux
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"mode": r.mode, "expected_mode": mode, "samples": log_obj.n_samples,
            "cause": r.cause, "read_s": read_s, "total_s": total, "replay_s": tm.total,
            "replays": tm.calls, "peak_rss_mb": peak_mb}


def bench():
    cases = {}
    with tempfile.TemporaryDirectory() as tmp:
        logs = write_logs(tmp)
        for mode in MODES:
            log, design = logs[mode]
            proc = subprocess.run([sys.executable, "-m", "toolbox.bench.diagnose", mode,
                                   str(log), design], capture_output=True, text=True,
                                  check=False)
            if proc.returncode != 0:
                last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
                cases[mode] = {"mode": mode, "error": last}
                continue
            cases[mode] = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"benchmark": "diagnose", "samples": SAMPLES, "target_s": TARGET_S,
            "target_mb": TARGET_MB, "modes": cases}


def format_result(r):
    lines = [f"bench diagnose: {r['samples']}-sample logs, one process per replay mode "
             f"(target <= {r['target_s']:g} s and <= {r['target_mb']:g} MB peak resident)"]
    for mode, c in r["modes"].items():
        if "error" in c:
            lines.append(f"  {mode}: failed: {c['error']}")
            continue
        ok = c["total_s"] <= r["target_s"] and c["peak_rss_mb"] <= r["target_mb"]
        lines.append(f"  {mode}: {c['total_s']:.2f} s (read {c['read_s']:.3f} s, replays "
                     f"{c['replay_s']:.2f} s in {c['replays']}), peak {c['peak_rss_mb']:.0f} MB,"
                     f" cause {c['cause']}{'' if ok else '  [over target]'}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(json.dumps(measure(*sys.argv[1:4])))
