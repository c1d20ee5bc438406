"""Replay: simulate the logged experiment with a (nominal or extended) model, in-process.

All simulations evaluate the CasADi models of :mod:`toolbox.models` (one source of truth),
with the per-sample step function unrolled over the log by CasADi's ``mapaccum`` (one call
per replay instead of one Python call per sample):

* :func:`simulate_encoder` -- the encoder model (:func:`toolbox.models.encoder.encoder`)
  driven by a position (reference-driven replay and the log generator);
* :func:`simulate_closed_loop` -- the 1-DOF plant (:func:`toolbox.models.plants.joint_plant`)
  sampled by the quantizer and closed by the design's controller (closed-loop replay);
* :func:`simulate_free_response` -- a rigid pendulum released from an initial state
  (free-response replay); see :mod:`toolbox.diagnose.dynamics`.

The FMU path plugs in at :func:`simulate_encoder_fmu` (same arguments and outputs as
:func:`simulate_encoder`, via fmpy on the FMUs of ``tics fmu build``).
"""

import math
from functools import lru_cache

import casadi as ca
import numpy as np

# encoder_parameters is re-exported: the diagnosis modules import it from here
from toolbox.fmi.compiled import accumulator
from toolbox.models.encoder import encoder, encoder_parameters  # noqa: F401
from toolbox.models.integration import rk4
from toolbox.models.plants import joint_plant



#: samples per ``mapaccum`` call: a whole-log ``mapaccum`` holds every step's work in
#: memory (about 13 kB per sample), chunks of this length keep a 20000-sample replay in a few
#: MB at the same speed
CHUNK = 1000


@lru_cache(maxsize=None)
def _chunk_runner(step, n):
    return step.mapaccum(f"{step.name()}_run", n)


def run_chunked(step, x0, inputs, *constants, chunk=CHUNK):
    """Run a step function ``step(x, inputs_k, *constants) -> (x_next, y_k)`` over every
    column of ``inputs`` (shape (m, N)); returns the outputs y (shape (p, N)) and the final
    state.

    Compiled where there is a C compiler (:func:`toolbox.fmi.compiled.accumulator`: one C
    loop over the samples, the step built once and cached), else ``chunk`` samples per
    call of CasADi's ``mapaccum``: the same operations in the same order, so the same bits
    either way (tested), the compiled loop 6-12x faster (docs/diagnosis.md, "Replay
    modes")."""
    inputs = np.asarray(inputs, float)
    compiled = accumulator(step)
    if compiled is not None:
        return compiled(x0, inputs, *constants)
    return _run_mapaccum(step, x0, inputs, *constants, chunk=chunk)


def _run_mapaccum(step, x0, inputs, *constants, chunk=CHUNK):
    """:func:`run_chunked` in CasADi's virtual machine, ``chunk`` samples per call."""
    n = inputs.shape[1]
    x = np.asarray(x0, float)
    outs = []
    for k in range(0, n, chunk):
        m = min(chunk, n - k)
        xs, y = _chunk_runner(step, m)(x, inputs[:, k:k + m], *constants)
        x = np.array(xs)[:, -1]
        outs.append(np.array(y))
    return np.hstack(outs), x


# ----------------------------------------------------------------------------- encoder
@lru_cache(maxsize=None)
def _encoder_step(kind):
    spec = encoder(kind)
    x, u, p = ca.SX.sym("x", 4), ca.SX.sym("u", 2), ca.SX.sym("p", len(spec.parameters))
    w, dt = ca.SX.sym("w", 3), ca.SX.sym("dt")
    step = ca.Function("step", [x, u, p, w, dt], [spec.f(x, u, p, w, dt), spec.h(x, u, p, w, dt)])
    return spec, step


def simulate_encoder(joint_type, t, q, v, parameters, seed=0):
    """Run the CasADi encoder model over a position history.

    Parameters
    ----------
    joint_type : {"revolute", "prismatic"}
    t : array_like, shape (N,)
        Sample times [s].
    q, v : array_like, shape (N,)
        Joint position [rad or m] and velocity [rad/s or m/s] at the sample times.
    parameters : dict
        From :func:`encoder_parameters`.
    seed : int
        Seed of the standard-normal draws (jitter, noise, missed counts).

    Returns
    -------
    counts : ndarray of int, shape (N,)
    q_measured : ndarray, shape (N,)
        Quantized position [rad or m].
    """
    spec, _ = _encoder_step(joint_type)
    t, q, v = (np.asarray(a, float) for a in (t, q, v))
    delay = parameters.get("delay", 0.0)
    if delay > 0:
        # the FMU runtime delays its inputs by linear interpolation in the history,
        # holding the first value before the start
        q = np.interp(t - delay, t, q)
        v = np.interp(t - delay, t, v)
    p = np.array([parameters[v_.name] for v_ in spec.parameters])
    n = len(t)
    w = np.random.default_rng(seed).standard_normal((3, n))
    dts = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    u = np.vstack([q, v])
    x0 = np.array(spec.x0(u[:, 0], p)).ravel()
    y, _ = run_chunked(_encoder_stream_step(joint_type), x0, np.vstack([u, w, dts]), p)
    return np.rint(y[0]).astype(np.int64), y[1]


@lru_cache(maxsize=None)
def _encoder_stream_step(kind):
    """The encoder step with the per-sample inputs (position, velocity, draws, step) in one
    column, for :func:`run_chunked`."""
    spec, step = _encoder_step(kind)
    x, col = ca.SX.sym("x", 4), ca.SX.sym("col", 6)
    p = ca.SX.sym("p", len(spec.parameters))
    x_next, y = step(x, col[:2], p, col[2:5], col[5])
    return ca.Function("encoder_step", [x, col, p], [x_next, y])


def simulate_encoder_fmu(fmu_path, t, q, v, parameters, seed=0):
    """The FMU replay seam: :func:`simulate_encoder` through fmpy on a built encoder FMU.

    Same arguments and outputs as :func:`simulate_encoder` plus the FMU path. In FMI
    co-simulation fmpy records direct-feedthrough outputs one step late (measured on our
    encoder FMU, tests/test_diagnose_outputs.py), so the outputs are shifted back by one sample.
    """
    import fmpy

    t = np.asarray(t, float)
    inputs = np.zeros(len(t), dtype=[("time", float), ("position", float), ("velocity", float)])
    inputs["time"], inputs["position"], inputs["velocity"] = t, q, v
    start = {k: (int(val) if k in ("lines", "decoding", "rounding", "seed") else val)
             for k, val in parameters.items()}
    start["seed"] = int(seed) + 1
    res = fmpy.simulate_fmu(str(fmu_path), start_time=t[0], stop_time=t[-1],
                            step_size=float(np.median(np.diff(t))),
                            output_interval=float(np.median(np.diff(t))), input=inputs,
                            start_values=start, output=["counts", "position_measured"])
    counts = np.asarray(res["counts"])[1:len(t) + 1]
    qm = np.asarray(res["position_measured"])[1:len(t) + 1]
    pad = len(t) - len(counts)
    if pad > 0:
        counts, qm = np.append(counts, [counts[-1]] * pad), np.append(qm, [qm[-1]] * pad)
    return counts.astype(np.int64), qm


# ----------------------------------------------------------------------------- closed loop
#: closed-loop replay parameters: the joint plant's (``equilibrium`` is unused by prismatic
#: plants, whose gravity load is a constant weight), the quantizer's and the controller's
CLOSED_LOOP_PARAMETERS = ("inertia", "damping", "coulomb", "v_eps", "load_inertia",
                          "stiffness", "damping_ratio", "load_damping", "asymmetry",
                          "gravity_torque", "equilibrium", "resolution", "kp", "kv", "gain",
                          "ripple_amplitude", "ripple_period", "ripple_phase")


def _plant_rhs(kind, P, u):
    """``rhs(x)`` of the joint plant under effort ``u``, ``P`` the symbols of
    :data:`CLOSED_LOOP_PARAMETERS` by name.

    Every term, the asymmetric Coulomb friction and the gravity load included, is the
    plant's own (:func:`toolbox.models.plants.joint_plant`); the force ripple of the
    catalog is added to its effort input."""
    plant = joint_plant(kind)
    pp = ca.vertcat(*[P[v.name] for v in plant.parameters])

    def rhs(xp):
        # force ripple (cogging, detent): an effort periodic in the motor-side position,
        # added to the applied effort (zero amplitude in the nominal model)
        ripple = P["ripple_amplitude"] * ca.sin(2 * ca.pi * xp[0] / P["ripple_period"]
                                                + P["ripple_phase"])
        return plant.f(xp, u + ripple, pp)

    return rhs


@lru_cache(maxsize=None)
def _closed_loop_step(kind, substeps, central):
    x = ca.SX.sym("x", 4 + 2)            # plant state, previous two measured positions
    r = ca.SX.sym("r")                   # setpoint
    p = ca.SX.sym("p", len(CLOSED_LOOP_PARAMETERS))
    dt = ca.SX.sym("dt")
    P = dict(zip(CLOSED_LOOP_PARAMETERS, ca.vertsplit(p)))
    res = P["resolution"]
    y = ca.floor(x[0] / res + 0.5) * res
    v_est = (y - x[5]) / (2 * dt) if central else (y - x[4]) / dt
    u = P["gain"] * P["kv"] * (P["kp"] * (r - y) - v_est)
    x_next = ca.vertcat(rk4(_plant_rhs(kind, P, u), x[:4], dt, substeps), y, x[4])
    return ca.Function("cl_step", [x, r, p, dt], [x_next, ca.vertcat(u, y, x[1])])


def simulate_closed_loop(kind, t, q_cmd, q0, parameters, substeps=2, central=True):
    """Closed-loop replay: plant, quantizer and the design's position/velocity controller.

    The controller is the EMPS drive's law (``data/emps/SOURCE.md``, checked on the data)::

        u_k = gain kv (kp (q_cmd_k - y_k) - v_k),   v_k = (y_k - y_{k-2}) / (2 dt)

    with ``y`` the quantized position (rounding to the grid of ``resolution``) and ``u`` held
    over the sample (zero-order hold); the plant is integrated by RK4 with ``substeps`` per
    sample.

    Parameters
    ----------
    kind : {"revolute", "prismatic"}
    t, q_cmd : array_like, shape (N,)
        Sample times [s] and setpoints [rad or m].
    q0 : float
        Initial position [rad or m] (at rest).
    parameters : dict
        Every name of :data:`CLOSED_LOOP_PARAMETERS`.

    Returns
    -------
    u, y, v : ndarray, shape (N,)
        Effort [N or N.m], measured position [rad or m], true velocity [m/s or rad/s].
    """
    t = np.asarray(t, float)
    p = np.array([float(parameters[k]) for k in CLOSED_LOOP_PARAMETERS])
    dt = float(np.median(np.diff(t)))
    res = parameters["resolution"]
    y0 = math.floor(q0 / res + 0.5) * res
    x0 = np.array([q0, 0.0, q0, 0.0, y0, y0])
    out, _ = run_chunked(_closed_loop_step(kind, int(substeps), bool(central)), x0,
                         np.asarray(q_cmd, float).reshape(1, -1), p, dt)
    return out[0], out[1], out[2]


# ----------------------------------------------------------------------------- open loop
@lru_cache(maxsize=None)
def _open_loop_step(kind, substeps):
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", len(CLOSED_LOOP_PARAMETERS))
    dt = ca.SX.sym("dt")
    P = dict(zip(CLOSED_LOOP_PARAMETERS, ca.vertsplit(p)))
    res = P["resolution"]
    y = ca.floor(x[0] / res + 0.5) * res
    return ca.Function("ol_step", [x, u, p, dt],
                       [rk4(_plant_rhs(kind, P, u), x, dt, substeps), ca.vertcat(y, x[0], x[1])])


def simulate_input_driven(kind, t, u, x0, parameters, substeps=2):
    """Input-driven replay: the logged effort drives the plant open loop (zero-order hold).

    Parameters
    ----------
    kind : {"revolute", "prismatic"}
    t, u : array_like, shape (N,)
        Sample times [s] and efforts [N.m or N].
    x0 : sequence of 2 floats
        Initial position [rad or m] and velocity [rad/s or m/s] (load side starts with it).
    parameters : dict
        Every name of :data:`CLOSED_LOOP_PARAMETERS` (the controller gains are unused).

    Returns
    -------
    y, q, v : ndarray, shape (N,)
        Quantized and true position, true velocity at the sample times.
    """
    t = np.asarray(t, float)
    p = np.array([float(parameters[k]) for k in CLOSED_LOOP_PARAMETERS])
    dt = float(np.median(np.diff(t)))
    x = np.array([x0[0], x0[1], x0[0], x0[1]], float)
    out, _ = run_chunked(_open_loop_step(kind, int(substeps)), x,
                         np.asarray(u, float).reshape(1, -1), p, dt)
    return out[0], out[1], out[2]


@lru_cache(maxsize=None)
def _sensitivity_step(step, n_state_directions, parameter_indices):
    """``step`` with forward sensitivities: the state carries ``S = dx/dtheta`` for the
    first ``n_state_directions`` initial-state directions and the parameters at
    ``parameter_indices``; the output adds ``dy/dtheta``."""
    n_x = step.size1_in(0)
    n_in, n_p = step.size1_in(1), step.size1_in(2)
    k = n_state_directions + len(parameter_indices)
    x, S = ca.SX.sym("x", n_x), ca.SX.sym("S", n_x, k)
    u, p, dt = ca.SX.sym("u", n_in), ca.SX.sym("p", n_p), ca.SX.sym("dt")
    x_next, y = step(x, u, p, dt)
    idx = list(parameter_indices)
    pad = ca.SX.zeros(n_x, n_state_directions)
    S_next = ca.mtimes(ca.jacobian(x_next, x), S) + ca.horzcat(pad, ca.jacobian(x_next, p)[:, idx])
    pad_y = ca.SX.zeros(y.size1(), n_state_directions)
    dy = ca.mtimes(ca.jacobian(y, x), S) + ca.horzcat(pad_y, ca.jacobian(y, p)[:, idx])
    return ca.Function(f"{step.name()}_sens", [ca.vertcat(x, ca.vec(S)), u, p, dt],
                       [ca.vertcat(x_next, ca.vec(S_next)), ca.vertcat(y, ca.vec(dy))])


def input_driven_sensitivity(kind, t, u, x0, parameters, wrt, substeps=2):
    """Input-driven replay with the derivatives of the true position.

    Returns
    -------
    q : ndarray (N,)
        True position [rad or m].
    dq : ndarray (N, 2 + len(wrt))
        Its derivatives with respect to the initial position, the initial velocity and the
        parameters named in ``wrt`` (forward sensitivities of the same RK4 steps).
    """
    t = np.asarray(t, float)
    p = np.array([float(parameters[k]) for k in CLOSED_LOOP_PARAMETERS])
    dt = float(np.median(np.diff(t)))
    idx = tuple(CLOSED_LOOP_PARAMETERS.index(w) for w in wrt)
    step = _sensitivity_step(_open_loop_step(kind, int(substeps)), 2, idx)
    k = 2 + len(idx)
    S0 = np.zeros((4, k))
    S0[[0, 2], 0] = 1.0          # both halves of the state start at the initial position
    S0[[1, 3], 1] = 1.0
    x = np.concatenate([[x0[0], x0[1], x0[0], x0[1]], S0.ravel(order="F")])
    # the sensitivity step's work is some 20 times the plain step's: shorter chunks
    out, _ = run_chunked(step, x, np.asarray(u, float).reshape(1, -1), p, dt,
                         chunk=CHUNK // 20)
    n_y = 3
    dy = out[n_y:].reshape(n_y, k, -1, order="F")
    return out[1], dy[1].T
