"""``tics bench cosim``: the seven-FMU teleoperation loop, 15 s at 1 kHz, four masters.

* our compiled kernel (:mod:`toolbox.cosim.kernel`: one C call per run), on one thread,
  on two (``threads=2``: the FMUs split over two threads within each step,
  window by window on one or two threads, whichever is faster under the load), and on two
  at every step (the split of a first run forced: what the switching avoids under load);
* ecos (ecospy) on the SSP archive exported from the same diagram (skipped, with a message,
  when ecospy or its ``libtbb12`` is missing), as it runs by default (its fixed-step
  algorithm steps the FMUs in parallel on TBB's threads) and restricted to one CPU (a
  child process pinned to one CPU before ecospy is loaded, so TBB starts no second
  thread: ecospy has no switch for its parallel stepping);
* libcosim (libcosimpy) on the same archive;
* fmpy's ``FMU2Slave`` driven step by step from Python (:mod:`toolbox.cosim.master_fmpy`).

Times are the stepping alone (kernel: the C call; ecos: ``step``; libcosim:
``execution.step``; fmpy: the Python loop). Every repeat runs, for each peer, the kernel's
three configurations and the peer back to back, so that the machine's load
affects them alike; a peer's ratio to either kernel is the median over the repeats of
(peer time / that kernel's time) in the same repeat, and the spread is the smallest and
largest of those ratios. The kernel's setup (FMU extraction, plan) is reported
separately, and the load average (``/proc/loadavg``, 1 minute) at each repeat.

Traces must agree: libcosim and fmpy run our default ordering (Jacobi), ecos its own
(``"jacobi-refresh"`` on its ``"accumulated"`` time grid, docs/cosim.md); the largest
difference of each from the kernel under that ordering, relative to each trace's peak, is
reported (ecos from one recorded run), and the kernel's two-thread traces must equal its
one-thread traces bit for bit.

The floor: ``model_us_per_step`` is the sum over the seven FMUs of each one stepped alone on
the inputs it saw in the loop (:class:`toolbox.bench.fmu_floor.Floor`, which checks that the
replayed outputs equal the loop's traces), i.e. the FMUs' own code, which every master pays
on one thread; ``model_us_per_step_2_threads`` is the larger of the two threads' sums under
the kernel's split: two threads at best. The floor is timed in every repeat between the
kernel's runs and each peer, so that each peer's time is split, in the same conditions, into
the FMUs' code and the peer's own work (``overhead_us_per_step``, median over the
repeats), and ``ceiling_ratio`` (median of peer / floor) and ``ceiling_ratio_2_threads``
(peer / the larger thread's sum) are the ratios a master with no work of its own would
reach against that peer: the FMUs' code is in every master's time, so no master can beat
them.
"""

import contextlib
import multiprocessing
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from toolbox.bench import fmu_floor
from toolbox.cosim import kernel, master_fmpy, ssp
from toolbox.cosim.results import max_relative_difference
from toolbox.design import load_design
from toolbox.systems.teleop import teleop_diagram

DURATION_S = 15.0
#: the peer-to-kernel ratio the loop is built for (docs/benchmarks.md)
TARGET_RATIO_ECOS = 10.0
#: the kernel's configurations, in the order each repeat runs them: one thread (the default), two (``threads=2``: each window of steps on one or two, whichever is faster under the load), and
#: two at every step (the timed split of a first run, forced: what the switching avoids)
KERNELS = ("kernel_1_thread", "kernel_2_threads", "kernel_2_threads_always")


def _pin_to_one_cpu():
    """Initializer of the one-CPU ecos process: before ecospy (and TBB) is loaded."""
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def _ecos_wall(path, dt):
    """One timed ecos run (in the one-CPU process)."""
    return ssp.run_ecos(path, [], dt, DURATION_S, observe=False).info["wall_s"]


def _peers(d, path, have_ecos, one_cpu):
    """Name -> function running one timed peer run of the loop (seconds of stepping)."""
    peers = {}
    if have_ecos:
        peers["ecos"] = lambda: ssp.run_ecos(path, [], d.dt, DURATION_S,
                                             observe=False).info["wall_s"]
        if one_cpu is not None:
            peers["ecos_1_cpu"] = lambda: one_cpu.submit(_ecos_wall, path, d.dt).result()
    peers["libcosim"] = lambda: ssp.run_libcosim(path, d.traces, d.dt, DURATION_S,
                                                 observe=False).info["wall_s"]
    peers["fmpy"] = lambda: master_fmpy.simulate(d, DURATION_S).info["wall_s"]
    return peers


def _load():
    """The 1-minute load average (None where /proc/loadavg does not exist)."""
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _agreement(d, path, have_ecos, ours, two):
    """Largest relative trace difference of each peer from the kernel (same ordering);
    ``two``: the options of the kernel on two threads at every step."""
    out = {"libcosim": max_relative_difference(
        ssp.run_libcosim(path, d.traces, d.dt, DURATION_S), ours)}
    out["fmpy"] = max_relative_difference(master_fmpy.simulate(d, DURATION_S), ours)
    # ecos's ordering on one thread and on two: the same bits
    refresh = [kernel.simulate(d, DURATION_S, ordering="jacobi-refresh",
                               time_grid="accumulated", **options)
               for options in ({"threads": 1}, two)]
    out["refresh_identical"] = all(np.array_equal(refresh[0][t], refresh[1][t])
                                   for t in d.traces)
    if have_ecos:
        out["ecos"] = max_relative_difference(ssp.run_ecos(path, d.traces, d.dt, DURATION_S),
                                              refresh[0])
    return out


def _larger_thread(by_block, split):
    """Two threads at best: the larger of the two threads' sums of the FMUs alone."""
    return max(sum(by_block[b] for b in lane) for lane in split)


def _floor_for(by_block, split):
    """The floor of a run on one thread (``split`` None) or on the two threads of ``split``."""
    return _larger_thread(by_block, split) if split else sum(by_block.values())


def _floor_summary(runs, n):
    """Median per FMU [us per step] over the floor's repeats (block -> wall seconds)."""
    by_block = {b: statistics.median(r[b] for r in runs) / n * 1e6 for b in runs[0]}
    return {"us_per_step": statistics.median(sum(r.values()) for r in runs) / n * 1e6,
            "us_per_step_by_block": by_block}


def _summary(values, n):
    """Median and [min, max] of run times in us per step."""
    us = [v / n * 1e6 for v in values]
    return statistics.median(us), [min(us), max(us)]


def bench(repeats=5):
    """Run the benchmark; returns the result dict (``format_result`` prints it)."""
    design = load_design("teleop_phantom")
    d = teleop_diagram(design)
    t0 = time.perf_counter()
    # compile the kernel, warm the caches, and time the split forced in one configuration
    first = kernel.simulate(d, 1.0, threads=2)
    options = {"kernel_1_thread": {"threads": 1}, "kernel_2_threads": {"threads": 2},
               "kernel_2_threads_always": {"threads": 2}}
    if first.info["threads"] == 2:
        options["kernel_2_threads_always"]["split"] = {
            name: k for k in (0, 1) for name in first.info["split"][k]}
    have_ecos = ssp.ecos_available()
    one_cpu_possible = have_ecos and hasattr(os, "sched_setaffinity")
    loads, runs = [], {name: [] for name in KERNELS}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        one_cpu = stack.enter_context(ProcessPoolExecutor(
            1, multiprocessing.get_context("spawn"), initializer=_pin_to_one_cpu)) \
            if one_cpu_possible else None
        path = ssp.export_ssp(d, Path(tmp) / "teleop.ssp", stop_time=DURATION_S)
        peers = _peers(d, path, have_ecos, one_cpu)
        if "ecos_1_cpu" in peers:
            peers["ecos_1_cpu"]()           # load ecospy in the one-CPU process
        replay = fmu_floor.Floor(d, DURATION_S, f"{tmp}/floor")
        # one entry per (repeat, peer), in the order of runs[k]: whose turn, the floor timed
        # between the kernel's runs and the peer (next to both), the peer's time
        order, floor_seq, walls = [], [], {name: [] for name in peers}
        for _ in range(repeats):
            loads.append(_load())
            for name, run in peers.items():
                for k in KERNELS:
                    runs[k].append(kernel.simulate(d, DURATION_S, **options[k]))
                order.append(name)
                floor_seq.append(replay.time())
                walls[name].append(run())
        agreement = _agreement(d, path, have_ecos, runs["kernel_1_thread"][0],
                               options["kernel_2_threads_always"])
    one = runs["kernel_1_thread"][0]
    n = one.info["steps"]
    floor = _floor_summary(floor_seq, n)
    split = runs["kernel_2_threads_always"][-1].info.get("split")
    result = {
        "benchmark": "cosim", "design": design.name, "fmus": len(d.blocks),
        "connections": len(d.connections), "traces": len(d.traces), "steps": n,
        "step_s": d.dt, "repeats": repeats, "ecos": have_ecos, "load_average": loads,
        "kernels": {},
        "two_threads_identical": agreement["refresh_identical"] and all(
            np.array_equal(one[t], runs[k][0][t]) for k in KERNELS for t in d.traces),
        "model_us_per_step": floor["us_per_step"],
        "model_us_per_step_by_block": floor["us_per_step_by_block"],
        "model_replay_identical": replay.identical,
        "peers": {},
        "target_ratio_ecos": TARGET_RATIO_ECOS,
    }
    for k in KERNELS:
        med, spread = _summary([r.info["wall_s"] for r in runs[k]], n)
        last = runs[k][-1].info
        result["kernels"][k] = {
            "us_per_step": med, "us_per_step_range": spread,
            "setup_s": statistics.median(r.info["setup_s"] for r in runs[k]),
            # against the floor of its own thread count, timed in the same repeat
            "overhead_us_per_step": statistics.median(
                (r.info["wall_s"] - _floor_for(f, r.info.get("split"))) / n * 1e6
                for r, f in zip(runs[k], floor_seq)),
            "two_thread_steps": statistics.median(r.info["two_thread_steps"] / n
                                                  for r in runs[k]),
            "split": last.get("split"),
        }
    for name in peers:
        floors = [f for who, f in zip(order, floor_seq) if who == name]
        med, spread = _summary(walls[name], n)
        result["peers"][name] = {
            "us_per_step": med, "us_per_step_range": spread,
            "overhead_us_per_step": statistics.median(
                (w - sum(f.values())) / n * 1e6 for w, f in zip(walls[name], floors)),
            "ceiling_ratio": statistics.median(
                w / sum(f.values()) for w, f in zip(walls[name], floors)),
            "ceiling_ratio_2_threads": statistics.median(
                w / _larger_thread(f, split) for w, f in zip(walls[name], floors))
            if split else None,
            "ordering": "jacobi" if name in ("libcosim", "fmpy") else
            "jacobi-refresh, accumulated",
        }
        diff, where = agreement["ecos" if name == "ecos_1_cpu" else name]
        result["peers"][name].update(max_rel_difference=diff, worst_trace=where)
        for k in KERNELS:
            mine = [r.info["wall_s"] for who, r in zip(order, runs[k]) if who == name]
            ratios = [p / w for p, w in zip(walls[name], mine)]
            result["peers"][name][f"ratio_to_{k}"] = statistics.median(ratios)
            result["peers"][name][f"ratio_to_{k}_range"] = [min(ratios), max(ratios)]
    by_block = result["model_us_per_step_by_block"]
    result["model_us_per_step_2_threads"] = _larger_thread(by_block, split) if split else None
    result["bench_wall_s"] = time.perf_counter() - t0
    return result


def format_result(r):
    loads = ", ".join("?" if v is None else f"{v:.2f}" for v in r["load_average"])
    lines = [
        (f"bench cosim: {r['design']}, {r['fmus']} FMUs, {r['connections']} connections, "
         f"{r['traces']} traces, {r['steps']} steps of {r['step_s'] * 1e3:g} ms, "
         f"medians of {r['repeats']} repeats [min, max]; load average {loads}"),
    ]
    labels = {"kernel_1_thread": "kernel, 1 thread", "kernel_2_threads": "kernel, 2 threads",
              "kernel_2_threads_always": "  always 2"}
    for k, v in r["kernels"].items():
        if k == "kernel_1_thread":
            extra = f" (setup {v['setup_s'] * 1e3:.0f} ms per run)"
        elif not v["split"]:
            extra = " (one thread: one CPU here)"
        else:
            extra = (f" (on two threads {v['two_thread_steps'] * 100:.0f} % of the steps, "
                     f"split {' | '.join(' '.join(s) for s in v['split'])})")
        low, high = v["us_per_step_range"]
        lines.append(f"  {labels[k]:17s} {v['us_per_step']:8.2f} us/step [{low:.2f}, "
                     f"{high:.2f}]{extra}")
    lines += [
        ("    two-thread traces identical to one thread's (jacobi, jacobi-refresh): "
         f"{r['two_threads_identical']}"),
        (f"  floor             {r['model_us_per_step']:8.2f} us/step: the FMUs' own code on "
         "one thread"),
        "    per FMU alone: " + ", ".join(f"{k} {v:.2f}" for k, v in
                                         r["model_us_per_step_by_block"].items()),
    ]
    if r["model_us_per_step_2_threads"] is not None:
        lines.append(f"    on the two threads' split: {r['model_us_per_step_2_threads']:.2f} "
                     "us/step (the larger thread's sum)")
    if not r["ecos"]:
        lines.append("  ecos     skipped: ecospy is not installed (pip install ecospy; it needs "
                     "Debian's libtbb12, `make tbb`)")
    for name, p in r["peers"].items():
        target = f", target >= {r['target_ratio_ecos']:g}x" if name == "ecos" else ""
        ceiling = f"{p['ceiling_ratio']:.1f}x on one thread"
        if p["ceiling_ratio_2_threads"] is not None:
            ceiling += f", {p['ceiling_ratio_2_threads']:.1f}x on the two threads' split"
        source = " (our SSP export)" if name in ("ecos", "libcosim") else \
            " (our SSP export, pinned to one CPU)" if name == "ecos_1_cpu" else ""
        lines.append(
            f"  {name:17s} {p['us_per_step']:8.2f} us/step [{p['us_per_step_range'][0]:.2f}, "
            f"{p['us_per_step_range'][1]:.2f}]{source}; max difference "
            f"{p['max_rel_difference']:.1e} ({p['worst_trace']}, {p['ordering']})")
        for k in ("kernel_1_thread", "kernel_2_threads"):
            lines.append(
                f"    = {p[f'ratio_to_{k}']:.1f}x the {k.replace('_', ' ')} "
                f"[{p[f'ratio_to_{k}_range'][0]:.1f}, {p[f'ratio_to_{k}_range'][1]:.1f}]"
                f"{target}")
        lines.append(f"    its own work {p['overhead_us_per_step']:.2f} us/step (its time minus "
                     f"the floor in the same repeat); ceiling for any master: {ceiling}")
    lines.append("  own work of the kernel (its time minus the floor of its thread count, same "
                 "repeat): " + ", ".join(
                     f"{labels[k].strip()} {v['overhead_us_per_step']:.2f}"
                     for k, v in r["kernels"].items()) + " us/step")
    return "\n".join(lines)
