"""``tics bench predict``: PQN sigmas over 10^5 configurations of phantom_premium, against
hand-vectorized numpy of the same sigmas and a Monte Carlo with the exact quantizer at one
configuration.

The theory is the generic path every design takes
(:func:`toolbox.analysis.operational_space.sigma_grid`: the symbolic Jacobian of the
design's kinematics through :class:`toolbox.analysis.batch.BatchFunction`, compiled C when a
C compiler is available). The numpy peer is what a designer would write by hand for this one
robot: the Phantom's Jacobian entries as numpy expressions of ``sin``/``cos`` of the joint
angles and ``sigma_j = sqrt(sum_i J_ji^2 Delta_i^2 / 12)``; the two agree to rounding
(checked, the difference is reported). Both end with the same assembly of the derivative
sigmas (:func:`with_derivatives`). They are timed interleaved, so that the machine's load
affects them alike; the ratio is given as the ratio of the medians and as its range over the
repeats. The generic path's one-time setup (the symbolic Jacobian, the C build into an empty
folder, and the same from the build cache) is timed on its own.

The Monte Carlo moves the joints on incommensurate sinusoids around the configuration
(amplitude 100 counts, so the Jacobian barely changes; about 23 counts per sample at peak,
so the quantization error is close to white; at A = 100 Delta the sine's amplitude
distribution still lowers the error variance by up to 0.029 Delta^2 / sqrt(A / Delta), about
3.5 %, per Widrow & Kollar's envelope: expect the simulated sigma 1-2 % below PQN), quantizes exactly, maps through the
forward kinematics and the same velocity filter, and estimates sigma_v of x from the error
against the unquantized signal. Its sample count is chosen for about 1 % relative standard
error; the ratio tells how much slower an estimate of one configuration by simulation is than
the theory for one configuration.
"""

import statistics
import tempfile
import time

import numpy as np

from toolbox.analysis import filters, joint_space, montecarlo, norms, operational_space
from toolbox.analysis.batch import BatchFunction, compiled_library
from toolbox.bench import median_time
from toolbox.design import load_design
from toolbox.errors import UserError


def with_derivatives(sx, h2):
    """Position sigmas and those of each filter's derivative estimate (sigma times the
    filter's H2 norm), shape (N, m, 1 + F).

    One contiguous block per filter (whole-array multiplications), seen through a
    transposed view: the same assembly for the theory and the peer.
    """
    out = np.empty((1 + len(h2),) + sx.shape)
    out[0] = sx
    for k, h in enumerate(h2, start=1):
        np.multiply(sx, h, out=out[k])
    return np.moveaxis(out, 0, -1)


def theory_sigmas(kinematics, covariance, q, exact=False):
    """PQN sigma of each operational coordinate for every configuration in q, shape (N, m),
    by the generic path (``exact``: with the C library's scalar sine and cosine)."""
    return operational_space.sigma_grid(kinematics, q, covariance, exact)


def theory_grid(kinematics, covariance, q, h2):
    """Position and derivative sigmas for every configuration in q, shape (N, m, 1 + F),
    by the generic path."""
    return with_derivatives(theory_sigmas(kinematics, covariance, q), h2)


def numpy_peer_sigmas(design, q):
    """The same as :func:`theory_sigmas`, written out by hand in numpy for the Phantom
    (independent joints; the Jacobian of ``toolbox.models.kinematics``' Phantom map)."""
    l1, l2 = design.robot_parameters["l1_m"], design.robot_parameters["l2_m"]
    var = np.asarray(design.resolutions, dtype=float) ** 2 / 12.0
    s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
    s2, c2 = np.sin(q[:, 1]), np.cos(q[:, 1])
    s3, c3 = np.sin(q[:, 2]), np.cos(q[:, 2])
    reach = l1 * c2 + l2 * s3                     # x = s1 reach, z = -l1 + c1 reach
    d_reach = (-l1 * s2, l2 * c3)                 # d reach / d(q2, q3)
    jx = (c1 * reach, s1 * d_reach[0], s1 * d_reach[1])
    jy = (l1 * c2, l2 * s3)                       # y = l2 - l2 c3 + l1 s2
    jz = (-s1 * reach, c1 * d_reach[0], c1 * d_reach[1])
    sx = np.empty((q.shape[0], 3))
    sx[:, 0] = np.sqrt(jx[0] ** 2 * var[0] + jx[1] ** 2 * var[1] + jx[2] ** 2 * var[2])
    sx[:, 1] = np.sqrt(jy[0] ** 2 * var[1] + jy[1] ** 2 * var[2])
    sx[:, 2] = np.sqrt(jz[0] ** 2 * var[0] + jz[1] ** 2 * var[1] + jz[2] ** 2 * var[2])
    return sx


def numpy_peer_grid(design, q, h2):
    """The same as :func:`theory_grid` with the peer's sigmas."""
    return with_derivatives(numpy_peer_sigmas(design, q), h2)


def _interleaved(fns, repeats):
    """Times of each function over ``repeats`` runs, the runs interleaved; also the last
    results."""
    times = [[] for _ in fns]
    results = [fn() for fn in fns]                # warm-up (builds, caches)
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            results[k] = fn()
            times[k].append(time.perf_counter() - t0)
    return times, results


def setup_times(design, covariance):
    """Seconds the generic path takes once per design and covariance, before any
    configuration: the kinematics and symbolic sigmas, the C build into an empty folder
    (None without a C compiler) and the evaluator from the build cache (generation, hash
    check, loading)."""
    t0 = time.perf_counter()
    fn = operational_space.sigma_expression(design.kinematics(), covariance)
    symbolic = time.perf_counter() - t0
    try:
        with tempfile.TemporaryDirectory() as tmp:
            build = compiled_library(fn, folder=tmp).seconds
    except UserError:
        build = None
    BatchFunction(fn)                             # into the build cache if not there yet
    t0 = time.perf_counter()
    evaluator = BatchFunction(fn)
    cached = time.perf_counter() - t0
    return {"backend": evaluator.backend, "vector_trig": evaluator.vector_trig,
            "setup_symbolic_s": symbolic, "setup_build_s": build, "setup_from_cache_s": cached}


def monte_carlo_sigma_v(design, q0, sys, n_samples, seed=0):
    """sigma of the x-velocity error at q0 by exact-quantizer simulation."""
    rng = np.random.default_rng(seed)
    kin = design.kinematics()
    t = np.arange(n_samples) * design.dt
    amp = 100 * design.resolutions
    # irrational frequency ratios keep the quantization error from repeating
    freq = 37.3 * np.array([1.0, np.sqrt(2), np.sqrt(3)])
    ph = rng.uniform(0, 2 * np.pi, 3)
    q = q0 + amp * np.sin(2 * np.pi * freq * t[:, None] + ph)
    ex = kin.forward(montecarlo.quantize(q, design.resolutions))[:, 0] - kin.forward(q)[:, 0]
    ev = montecarlo.apply_filter(sys, ex)[1000:]
    return float(ev.std())


def bench(n_configs=100_000, repeats=11):
    d = load_design("phantom_premium")
    spec = d.filters[0]
    sys = filters.from_spec(spec, d.dt)
    h2 = np.array([norms.h2_norm(filters.from_spec(f, d.dt)) for f in d.filters])
    rng = np.random.default_rng(0)
    q = rng.uniform([-1.0, -0.5, -0.2], [1.0, 1.0, 1.2], (n_configs, 3))
    kin, cov = d.kinematics(), joint_space.pqn_covariance(d.resolutions)
    setup = setup_times(d, cov)
    times, (ours, peer, ours_grid, peer_grid, ours_exact) = _interleaved(
        [lambda: theory_sigmas(kin, cov, q), lambda: numpy_peer_sigmas(d, q),
         lambda: theory_grid(kin, cov, q, h2), lambda: numpy_peer_grid(d, q, h2),
         lambda: theory_sigmas(kin, cov, q, exact=True)], repeats)
    med = [statistics.median(t) for t in times]
    t_theory, t_peer = med[0], med[1]
    ratios = [p / g for p, g in zip(times[1], times[0])]
    grid_ratios = [p / g for p, g in zip(times[3], times[2])]
    exact_ratios = [p / g for p, g in zip(times[1], times[4])]
    peer_diff = float(max(np.max(np.abs(ours - peer) / np.abs(peer)),
                          np.max(np.abs(ours_grid - peer_grid) / np.abs(peer_grid))))
    q0 = np.array([0.1, 0.2, 0.3])
    n_mc = 200_000
    t_mc, sig_mc = median_time(lambda: monte_carlo_sigma_v(d, q0, sys, n_mc), max(1, repeats // 2))
    sig_th = float(theory_grid(kin, cov, q0[None], h2)[0, 0, 1])
    per_config = t_theory / n_configs
    return {
        "benchmark": "predict",
        "design": d.name,
        "filter": spec.name,
        "n_configurations": n_configs,
        **setup,
        "theory_median_s": t_theory,
        "configurations_per_s": n_configs / t_theory,
        "theory_spread_s": (min(times[0]), max(times[0])),
        "numpy_peer_median_s": t_peer,
        "numpy_peer_spread_s": (min(times[1]), max(times[1])),
        "numpy_peer_configurations_per_s": n_configs / t_peer,
        "ratio_numpy_peer_to_theory": t_peer / t_theory,
        "ratio_numpy_peer_to_theory_spread": (min(ratios), max(ratios)),
        "with_derivatives_theory_median_s": med[2],
        "with_derivatives_numpy_peer_median_s": med[3],
        "with_derivatives_ratio": med[3] / med[2],
        "with_derivatives_ratio_spread": (min(grid_ratios), max(grid_ratios)),
        "n_filters": len(h2),
        "exact_theory_median_s": med[4],
        "exact_ratio": t_peer / med[4],
        "exact_ratio_spread": (min(exact_ratios), max(exact_ratios)),
        "exact_max_relative_difference": float(np.max(np.abs(ours - ours_exact) / ours_exact)),
        "numpy_peer_max_relative_difference": peer_diff,
        "monte_carlo_samples": n_mc,
        "monte_carlo_median_s": t_mc,
        "monte_carlo_sigma_v_x": sig_mc,
        "theory_sigma_v_x": sig_th,
        "monte_carlo_relative_difference": sig_mc / sig_th - 1,
        "ratio_monte_carlo_to_theory_per_configuration": t_mc / per_config,
        "repeats": repeats,
    }


def format_result(r):
    build = ("no C compiler" if r["setup_build_s"] is None
             else f"C build {r['setup_build_s']:.2f} s (gcc, into an empty folder)")

    def ms(s):
        return f"{s * 1e3:.1f}"

    return "\n".join([
        f"bench predict: {r['design']}, filter {r['filter']}, {r['n_configurations']} "
        f"configurations, medians of {r['repeats']} interleaved runs (min..max)",
        f"  setup, once per design (not in the times below): kinematics and symbolic sigmas "
        f"{r['setup_symbolic_s']*1e3:.0f} ms; {build}; from the build cache "
        f"{r['setup_from_cache_s']*1e3:.0f} ms; evaluation: {r['backend']}"
        f"{', vector sin/cos' if r['vector_trig'] else ''}",
        f"  sigmas, generic path: {ms(r['theory_median_s'])} ms "
        f"({ms(r['theory_spread_s'][0])}..{ms(r['theory_spread_s'][1])}) = "
        f"{r['configurations_per_s']:.3g} configurations/s",
        f"  sigmas, hand-vectorized numpy (Phantom only): {ms(r['numpy_peer_median_s'])} ms "
        f"({ms(r['numpy_peer_spread_s'][0])}..{ms(r['numpy_peer_spread_s'][1])}) = "
        f"{r['numpy_peer_configurations_per_s']:.3g} configurations/s",
        f"  peer / generic path: {r['ratio_numpy_peer_to_theory']:.2f}x (ratio of the medians; "
        f"{r['ratio_numpy_peer_to_theory_spread'][0]:.2f}.."
        f"{r['ratio_numpy_peer_to_theory_spread'][1]:.2f} per run; target >= 1.5)",
        f"  with the derivative sigmas of {r['n_filters']} filters (the same assembly for "
        f"both): generic {ms(r['with_derivatives_theory_median_s'])} ms, peer "
        f"{ms(r['with_derivatives_numpy_peer_median_s'])} ms, peer / generic "
        f"{r['with_derivatives_ratio']:.2f}x ({r['with_derivatives_ratio_spread'][0]:.2f}.."
        f"{r['with_derivatives_ratio_spread'][1]:.2f}); max difference "
        f"{r['numpy_peer_max_relative_difference']:.1e} relative",
        f"  generic path with the scalar sin/cos (exact: CasADi's bits): "
        f"{ms(r['exact_theory_median_s'])} ms, peer / exact {r['exact_ratio']:.2f}x "
        f"({r['exact_ratio_spread'][0]:.2f}..{r['exact_ratio_spread'][1]:.2f}); vector vs "
        f"exact {r['exact_max_relative_difference']:.1e} relative",
        f"  Monte Carlo at one configuration ({r['monte_carlo_samples']} samples): "
        f"{ms(r['monte_carlo_median_s'])} ms, sigma_v_x {r['monte_carlo_sigma_v_x']:.4g} "
        f"vs theory {r['theory_sigma_v_x']:.4g} m/s ({100*r['monte_carlo_relative_difference']:+.1f} %)",
        f"  ratio Monte Carlo / theory per configuration: "
        f"{r['ratio_monte_carlo_to_theory_per_configuration']:.3g}x",
    ])
