"""Closed-loop quantization noise: the sampled-data loop linearized, PQN at every encoder.

The diagram's one communication step under the ordering rule of
:mod:`toolbox.cosim.diagram` is written symbolically in CasADi from the blocks' own models
(the :class:`~toolbox.models.spec.ModelSpec` behind each tics FMU, with the RK4 substeps of
the FMU runtime for continuous ones; the matrices of in-process filter blocks). With the
state ``S_k = (x_k, u_(k-1))`` (block states after the step to ``t_k``, inputs held over
it)::

    y_k     = h(x_k, u_(k-1)) + G e_k          outputs sampled at t_k
    u_k     = connections(y_k)                  (unconnected inputs keep their value)
    x_(k+1) = F(x_k, u_k)                       every block's doStep
    S_(k+1) = (x_(k+1), u_k)

Each encoder's quantizer is replaced by ``position_measured = position + e`` (PQN: ``e``
white, uniform, variance ``Delta^2 / 12``, independent between encoders). Linearizing at an
operating point ``S*`` (an equilibrium of the noise-free loop) gives
``S_(k+1) = A S_k + B e_k``, ``z_k = C S_k + D e_k`` for any traced outputs ``z``, and the
steady-state covariance follows from the discrete Lyapunov equation
``Sigma = A Sigma A^T + B Q B^T``, ``cov(z) = C Sigma C^T + D Q D^T``. This goes past the
paper, which treats the open-loop filter only: here the noise force moves the arms, which
the encoders see again.

States that cannot influence the requested outputs (the time state of the hand model,
encoder bookkeeping states) are removed first: they are exactly irrelevant, and some have
an eigenvalue 1 that would make the Lyapunov equation singular.
"""

import math
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from toolbox.errors import UserError
from toolbox.models.integration import rk4

#: tics encoder models and how their quantized outputs map to inputs
ENCODER_MODELS = {"encoder": 1, "linear_encoder": 1, "encoder_bank3": 3}


@dataclass
class LinearLoop:
    """The linearized loop ``S+ = A S + B e``, ``z = C S + D e``.

    Attributes
    ----------
    A, B, C, D : ndarray
    noise : list of str
        The encoder outputs that carry ``e`` (``"block.port"``), in column order of ``B``.
    noise_variance : ndarray
        ``Delta_i^2 / 12`` [unit^2] per noise input.
    outputs : list of str
        The traced outputs ``z`` (rows of ``C``).
    operating_point : dict
        ``"block.port"`` -> output value at the operating point.
    residual : float
        ``max |Phi(S*) - S*|`` of the operating point (0 for an exact equilibrium).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    noise: list
    noise_variance: np.ndarray
    outputs: list
    operating_point: dict
    residual: float

    def covariance(self):
        """Steady-state covariance of the outputs ``z`` [unit^2], shape (m, m); ``inf``
        entries with a warning when the loop is unstable."""
        A = self.A
        rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
        m = len(self.outputs)
        if rho >= 1:
            warnings.warn(f"closed loop is unstable (spectral radius {rho:.6g} >= 1): noise "
                          "variance is infinite", RuntimeWarning, stacklevel=2)
            return np.full((m, m), np.inf)
        return self._steady_state()[2]

    def _steady_state(self):
        """``(Q, state covariance, output covariance)`` of a stable loop."""
        Q = np.diag(self.noise_variance)
        sigma = scipy.linalg.solve_discrete_lyapunov(self.A, self.B @ Q @ self.B.T)
        return Q, sigma, self.C @ sigma @ self.C.T + self.D @ Q @ self.D.T

    def sigmas(self):
        """Standard deviation of each output [unit], dict ``"block.port"`` -> sigma."""
        return dict(zip(self.outputs, np.sqrt(np.diag(self.covariance()))))

    @property
    def spectral_radius(self):
        return float(np.max(np.abs(np.linalg.eigvals(self.A)))) if self.A.size else 0.0

    @property
    def correlation_steps(self):
        """Decay time of the slowest mode [steps], ``-1 / ln rho`` (``inf`` when unstable)."""
        rho = self.spectral_radius
        if rho >= 1:
            return math.inf
        return -1.0 / math.log(rho) if rho > 0 else 0.0

    def sigma_relative_error(self, n_samples):
        """Relative standard error of each output's sigma estimated from ``n_samples``
        consecutive samples of the steady-state noise.

        For a Gaussian process ``var(mean z^2) = 2 sigma^4 sum_|k|<N (1 - |k|/N) r(k)^2 / N``
        (``r`` the autocorrelation, from ``cov(z_(j+k), z_j) = C A^k Sigma C^T`` for
        ``k >= 1``), so the sigma's relative error is ``sqrt(sum (1 - |k|/N) r(k)^2 / (2 N))``.
        Filtered uniform noise has a kurtosis below the Gaussian 3, so this is an upper
        bound (measured 0-15 % above the scatter of repeated runs). A lightly damped loop has
        a long correlation and needs many samples: this sizes a Monte Carlo comparison.

        Returns
        -------
        ndarray
            One relative error per output (``inf`` for an unstable loop).
        """
        m = len(self.outputs)
        tau = self.correlation_steps
        if not math.isfinite(tau):
            return np.full(m, np.inf)
        Q, sigma, cov = self._steady_state()
        var = np.diag(cov)
        # lag 0 with the direct term; later lags through A only (e is white)
        total = np.ones(m)
        X = self.A @ (sigma @ self.C.T + self.B @ Q @ self.D.T)
        # r(k) decays like rho^k: 40 decay times leave e^-80 of r^2
        for k in range(1, min(int(math.ceil(40 * tau)) + 1, int(n_samples))):
            r = np.einsum("ij,ji->i", self.C, X) / var
            total += 2 * (1 - k / n_samples) * r ** 2
            X = self.A @ X
        return np.sqrt(total / (2 * float(n_samples)))


class _Sym:
    """Symbolic state, held inputs and equations of one block."""

    def __init__(self, block, dt):
        self.block = block
        self.name = block.name
        self.in_names = list(block.inputs)
        self.out_names = list(block.outputs)
        self.u = ca.SX.sym(f"u_{block.name}", len(self.in_names))
        self.u_start = np.array([p.start for p in block.inputs.values()], dtype=float)
        self.e = []
        # parameters stay symbols (their values an input): one compiled Jacobian serves every
        # run of a diagram that differs in parameter values only (covariance_along)
        self.p = ca.SX.sym(f"p_{block.name}", 0)
        self.p_value = np.zeros(0)
        kind = block.kind
        if kind == "fmu":
            self._fmu(dt)
        elif kind == "ss":
            self._ss()
        elif kind == "spec":
            self._spec()
        elif kind == "source":
            self.x = ca.SX.sym(f"x_{block.name}", 0)
            vals = block.values(np.array([0.0]))[0]
            self.y = ca.DM(vals)
            self.x_next = self.x
            self.x0 = lambda u: np.zeros(0)
        else:
            raise UserError(f"block {block.name!r}: cannot linearize a {kind!r} block")

    def _ss(self):
        b = self.block
        nx, nch = b.n_states, b.n_channels
        self.x = ca.SX.sym(f"x_{b.name}", (nx + 1) * nch)
        xs = [self.x[i * (nx + 1):i * (nx + 1) + nx] for i in range(nch)]
        held = [self.x[i * (nx + 1) + nx] for i in range(nch)]
        A, B, C = ca.DM(b.A), ca.DM(b.B), ca.DM(b.C).T
        self.y = ca.vertcat(*held)
        # the next state is built from the *new* held inputs (see jacobi_map)
        self.f = ca.Function("f", [self.x, self.u, self.p], [ca.vertcat(*[
            ca.vertcat(A @ xs[i] + B * self.u[i], C @ xs[i] + b.D * self.u[i])
            for i in range(nch)])])

        def x0(u):
            x, h = b.initial_state(np.asarray(u, dtype=float))
            return np.concatenate([np.append(x[:, i], h[i]) for i in range(nch)])

        self.x0 = x0

    def _spec(self):
        b = self.block
        spec = b.spec
        self.x = ca.SX.sym(f"x_{b.name}", len(spec.states))
        self.p_value = np.asarray(ca.DM(b.p), dtype=float).ravel()
        self.p = p = ca.SX.sym(f"p_{b.name}", self.p_value.size)
        u_spec = ca.vertcat(*[self.u[self.in_names.index(v.name)] for v in spec.inputs])
        self.y = spec.h(self.x, u_spec, p)
        self.f = ca.Function("f", [self.x, self.u, p], [spec.f(self.x, u_spec, p)])
        self.x0 = lambda u: b.initial_state(np.asarray(u, dtype=float))

    def _fmu(self, dt):
        b = self.block
        iface = b.spec()
        if iface is None:
            raise UserError(f"block {b.name!r}: FMU {b.model!r} is not a tics model; its "
                            "equations are needed to linearize the loop")
        spec = iface.spec
        values = iface.parameter_values({k: v for k, v in b.parameters.items()})
        p = ca.DM(values[:len(spec.parameters)])
        self.p_value = np.asarray(p, dtype=float).ravel()
        self.p = ca.SX.sym(f"p_{b.name}", self.p_value.size)
        n_sub = int(values[-1]) if iface.continuous else 1
        # block ports are in modelDescription order; the spec's vectors in spec order
        u_spec = ca.vertcat(*[self.u[self.in_names.index(v.name)] for v in spec.inputs]) \
            if spec.inputs else ca.SX(0, 1)
        self.x = ca.SX.sym(f"x_{b.name}", len(spec.states))
        extra = []
        if spec.noise:
            extra.append(ca.DM.zeros(len(spec.noise)))
            if spec.f.n_in() == 5:
                extra.append(ca.DM(dt))
        ps = self.p
        y_spec = spec.h(self.x, u_spec, ps, *extra)
        if iface.continuous:
            self.f = ca.Function("f", [self.x, self.u, ps],
                                 [rk4(lambda s: spec.f(s, u_spec, ps), self.x, dt, n_sub)])
        else:
            self.f = ca.Function("f", [self.x, self.u, ps],
                                 [spec.f(self.x, u_spec, ps, *extra)])
        out_index = {v.name: i for i, v in enumerate(spec.outputs)}
        ys = [y_spec[out_index[n]] for n in self.out_names]
        if b.model in ENCODER_MODELS:
            # PQN: quantized position = position + e (the quantizer has zero derivative)
            for j, n in enumerate(self.out_names):
                if n.startswith("position_measured"):
                    suffix = n[len("position_measured"):]
                    e = ca.SX.sym(f"e_{b.name}_{n}")
                    ys[j] = self.u[self.in_names.index("position" + suffix)] + e
                    self.e.append((f"{b.name}.{n}", e, self._resolution(iface, suffix)))
        self.y = ca.vertcat(*ys)
        order = [self.in_names.index(v.name) for v in spec.inputs]
        if spec.x0 is not None:
            fx0 = spec.x0
            self.x0 = lambda u: np.asarray(fx0(np.asarray(u)[order], p)).ravel()
        else:
            start = np.array([v.start for v in spec.states], dtype=float)
            self.x0 = lambda u: start

    def _resolution(self, iface, suffix):
        b = self.block
        get = lambda k: float(b.parameter_value(k + suffix))  # noqa: E731
        per = 2 * math.pi if b.model != "linear_encoder" else 1.0
        K = get("lines") * get("decoding") * get("gear_ratio") / per
        return 1.0 / K


@dataclass
class LoopMap:
    """One communication step of a diagram, symbolic, with PQN at its encoders.

    Attributes
    ----------
    step : casadi.Function
        ``(S, e) -> (S_next, z)``: the loop's state after one step and the requested outputs
        ``z`` sampled at the step's start.
    jacobians : casadi.Function
        ``(S, e) -> (A, B, C, D)``: derivatives of ``S_next`` and ``z`` with respect to
        ``S`` and ``e``.
    initial_state : ndarray
        ``S_0`` after the masters' initialization (sources at ``t0``).
    noise, noise_variance, outputs :
        As in :class:`LinearLoop`.
    all_outputs : casadi.Function
        ``(S, e) -> y`` every block output, indexed by :attr:`y_index`.
    y_index : dict
        ``"block.port"`` -> row of ``all_outputs``.
    parametric_jacobians : casadi.Function
        ``(S, e, p) -> (A, B, C, D)`` with the blocks' parameters ``p`` an input (the same
        function for every parameter value: compiled once, :func:`covariance_along`).
    parameters : ndarray
        The diagram's values of ``p``.
    parametric_step : casadi.Function
        ``(S, e, p) -> (S_next, z)``.
    """

    step: ca.Function
    jacobians: ca.Function
    initial_state: np.ndarray
    noise: list
    noise_variance: np.ndarray
    outputs: list
    all_outputs: ca.Function
    y_index: dict
    parametric_jacobians: ca.Function = None
    parameters: np.ndarray = None
    parametric_step: ca.Function = None

    @property
    def n_noise(self):
        return len(self.noise)


def loop_map(diagram, outputs):
    """The symbolic one-step map of a diagram's loop (see the module docstring).

    Parameters
    ----------
    diagram : Diagram
    outputs : sequence of str
        ``"block.port"`` outputs whose noise is wanted.

    Returns
    -------
    LoopMap
    """
    syms = [_Sym(b, diagram.dt) for b in diagram.blocks.values()]
    y_index, off = {}, 0
    for s in syms:
        for j, n in enumerate(s.out_names):
            y_index[f"{s.name}.{n}"] = off + j
        off += len(s.out_names)
    X = ca.vertcat(*[s.x for s in syms])
    Uh = ca.vertcat(*[s.u for s in syms])
    E = [e for s in syms for e in s.e]
    if not E:
        raise UserError(f"diagram {diagram.name}: no tics encoder block to inject noise at")
    e_sym = ca.vertcat(*[e for _, e, _ in E])
    Y = ca.vertcat(*[s.y for s in syms])
    # held inputs after the transfer at t_k
    u_new = []
    for s in syms:
        for j, n in enumerate(s.in_names):
            src = diagram.source_of(f"{s.name}.{n}")
            u_new.append(Y[y_index[src]] if src is not None else s.u[j])
    U_new = ca.vertcat(*u_new)
    # substitute the new inputs into every block's step
    u_split, k = [], 0
    for s in syms:
        u_split.append(U_new[k:k + len(s.in_names)])
        k += len(s.in_names)
    X_next = ca.vertcat(*[s.f(s.x, u, s.p) if s.x.numel() else ca.SX(0, 1)
                          for s, u in zip(syms, u_split)])
    P = ca.vertcat(*[s.p for s in syms])
    p_value = np.concatenate([s.p_value for s in syms])
    S = ca.vertcat(X, Uh)
    S_next = ca.vertcat(X_next, U_new)
    missing = [o for o in outputs if o not in y_index]
    if missing:
        raise UserError(f"linearize: unknown outputs {missing}")
    Z = ca.vertcat(*[Y[y_index[o]] for o in outputs])
    step_p = ca.Function("step", [S, e_sym, P], [S_next, Z])
    step = _bind(step_p, p_value)
    fy = _bind(ca.Function("y", [S, e_sym, P], [Y]), p_value)
    jac_p = ca.Function("loop_jacobians", [S, e_sym, P],
                        [ca.jacobian(S_next, S), ca.jacobian(S_next, e_sym),
                         ca.jacobian(Z, S), ca.jacobian(Z, e_sym)])
    jac = _bind(jac_p, p_value)
    # initialization as in the masters: set inputs, read outputs, transfer, once per block
    u_num = {s.name: s.u_start.copy() for s in syms}
    n_e = e_sym.numel()
    for _ in range(len(syms)):
        xs = np.concatenate([np.asarray(s.x0(u_num[s.name]), dtype=float).ravel()
                             for s in syms])
        us = np.concatenate([u_num[s.name] for s in syms])
        y_num = np.asarray(fy(np.concatenate([xs, us]), np.zeros(n_e))).ravel()
        for s in syms:
            for j, n in enumerate(s.in_names):
                src = diagram.source_of(f"{s.name}.{n}")
                if src is not None:
                    u_num[s.name][j] = y_num[y_index[src]]
    xs = np.concatenate([np.asarray(s.x0(u_num[s.name]), dtype=float).ravel() for s in syms])
    state = np.concatenate([xs, np.concatenate([u_num[s.name] for s in syms])])
    return LoopMap(step, jac, state, [r for r, _, _ in E],
                   np.array([d ** 2 / 12 for _, _, d in E]), list(outputs), fy, y_index,
                   jac_p, p_value, step_p)


def _bind(fn, p_value):
    """``fn(S, e, p)`` as a function of ``(S, e)`` with the parameters' values."""
    S, e = ca.SX.sym("S", fn.size1_in(0)), ca.SX.sym("e", fn.size1_in(1))
    return ca.Function(fn.name(), [S, e], fn.call([S, e, ca.SX(ca.DM(p_value))]))


def linearize(diagram, outputs, settle_steps=2000, tol=1e-12):
    """Linearize a diagram's loop with PQN at its encoders.

    Parameters
    ----------
    diagram : Diagram
        Its sources are held at their ``t0`` values; the noise-free loop must settle to an
        equilibrium (a teleoperation loop holding still).
    outputs : sequence of str
        ``"block.port"`` outputs whose noise is wanted.
    settle_steps : int
        Steps of the noise-free map run from the initialization to reach the equilibrium.
    tol : float
        Convergence of the settling [max abs state change per step].

    Returns
    -------
    LinearLoop
    """
    m = loop_map(diagram, outputs)
    state = m.initial_state
    zero = np.zeros(m.n_noise)
    # only states that matter for the outputs must settle (a clock state never does)
    A, _, C, _ = [np.asarray(v) for v in m.jacobians(state, zero)]
    keep = _relevant_states(A, C)
    residual = math.inf
    for _ in range(int(settle_steps)):
        nxt = np.asarray(m.step(state, zero)[0]).ravel()
        residual = float(np.max(np.abs(nxt - state)[keep])) if keep else 0.0
        state = nxt
        if residual <= tol:
            break
    A, B, C, D = [np.asarray(v) for v in m.jacobians(state, zero)]
    keep = _relevant_states(A, C)
    A, B, C = A[np.ix_(keep, keep)], B[keep], C[:, keep]
    y_op = np.asarray(m.all_outputs(state, zero)).ravel()
    op = {ref: float(y_op[i]) for ref, i in m.y_index.items()}
    return LinearLoop(A, B, C, D, m.noise, m.noise_variance, m.outputs, op, residual)


@dataclass
class MotionCovariance:
    """PQN covariance propagated along the loop's noise-free trajectory.

    Attributes
    ----------
    variance : ndarray, shape (n_steps + 1, m)
        ``diag(C_k P_k C_k^T + D_k Q D_k^T)`` of the outputs at each ``t_k`` [unit^2].
    nominal : ndarray, shape (n_steps + 1, m)
        The outputs of the noise-free loop at each ``t_k``.
    outputs : list of str
    """

    variance: np.ndarray
    nominal: np.ndarray
    outputs: list

    def sigmas(self, start=0):
        """Root of the variance averaged over ``t_k``, ``k >= start`` [unit], dict per
        output: the sigma a pooled sample of the run's noise estimates."""
        return dict(zip(self.outputs, np.sqrt(np.mean(self.variance[start:], axis=0))))


def covariance_along(diagram, outputs, n_steps, initial_covariance=None, compiled="auto"):
    """Time-varying PQN covariance along the noise-free trajectory of a moving loop.

    The loop is linearized at every step of its own noise-free trajectory from the masters'
    initialization (the motion comes from the diagram's sources and the models' own time
    states), and the covariance of the state deviation is propagated exactly::

        P_(k+1) = A_k P_k A_k^T + B_k Q B_k^T,      cov z_k = C_k P_k C_k^T + D_k Q D_k^T

    with ``A_k, B_k, C_k, D_k`` the Jacobians of :func:`loop_map` at ``S_k``. ``P_0 = 0``: the
    noise starts with the run, as in a co-simulation that differences a quantized run and a
    noise-free one. This is the prediction that the co-simulation of a moving loop estimates;
    :func:`linearize` gives its limit for a loop at rest.

    Parameters
    ----------
    diagram : Diagram
    outputs : sequence of str
    n_steps : int
        Communication steps (the co-simulation's ``duration / dt``).
    initial_covariance : ndarray, optional
        ``P_0`` (default zero).
    compiled : {"auto", True, False}, optional
        Evaluate the step and the Jacobians as C compiled with the system's compiler (cached
        in the co-simulation build directory; about 10 s CPU to build once per loop
        structure, then 0.4-0.6 ms per step for the teleoperation loop); False, or no
        compiler, uses CasADi's virtual machine (about 2-3 ms per step there). ``"auto"``:
        the compiled object when it is cached, or when ``n_steps`` is at least
        :data:`COMPILE_MIN_STEPS` (where the build pays for itself). Same numbers either way
        (measured: identical).

    Returns
    -------
    MotionCovariance
    """
    m = loop_map(diagram, outputs)
    steps = int(n_steps) + 1
    if compiled == "auto":
        compiled = "cached" if int(n_steps) < COMPILE_MIN_STEPS else True
    step, jac, keep = _along_functions(m, compiled)
    S, nominal = _trajectory(step, m, steps)
    q = m.noise_variance
    n_keep = len(keep)
    P = np.zeros((n_keep, n_keep)) if initial_covariance is None else \
        np.array(initial_covariance, float)[np.ix_(keep, keep)]
    var = np.empty((steps, len(m.outputs)))
    e = np.zeros(m.n_noise)
    for k in range(steps):
        A, B, C, D = jac(S[k], e, m.parameters)
        # diag(C P C^T) as a row sum of (C P) * C: one matrix product (BLAS) instead of
        # einsum's three-operand loop, five times faster at the teleoperation loop's size
        var[k] = np.einsum("ij,ij->i", C @ P, C) + (D * D) @ q
        P = A @ P @ A.T + (B * q) @ B.T
    return MotionCovariance(var, nominal, list(m.outputs))


#: Steps from which ``covariance_along(compiled="auto")`` builds the C when it is not cached
#: (the build, about 10 s CPU, against about 2 ms per step saved)
COMPILE_MIN_STEPS = 5000
#: gcc flags of the compiled step and Jacobians: IEEE semantics kept (no contraction),
#: little optimization (the Jacobians are 2e5 straight-line instructions for the teleoperation
#: loop: measured 8 s to compile at -O0 for 0.36 ms per evaluation, 29 s at -O1 for 0.13 ms)
_CFLAGS = ("-O0", "-shared", "-fPIC", "-ffp-contract=off")


def _along_functions(m, compiled=True):
    """The step and the Jacobians restricted to the states that influence the outputs
    (structurally: the same along the whole trajectory), as numpy-level callables, compiled
    with the system's C compiler when there is one (cached by the hash of the generated
    code: the parameters are inputs, so every run of one diagram shares it), else CasADi's
    virtual machine. ``compiled``: True, False or ``"cached"`` (only an object already
    built)."""
    J = m.parametric_jacobians
    sp = lambda i: np.array(ca.DM(J.sparsity_out(i), 1))  # noqa: E731
    keep = _relevant_states(sp(0), sp(2))
    S, e, p = J.sx_in()
    A, B, C, D = J(S, e, p)
    jac = ca.Function("tics_along_jacobians", [S, e, p],
                      [ca.densify(A[keep, keep]), ca.densify(B[keep, :]),
                       ca.densify(C[:, keep]), ca.densify(D)])
    step = ca.Function("tics_along_step", [S, e, p],
                       [ca.densify(v) for v in m.parametric_step.call([S, e, p])])
    fns = _compiled([step, jac], build=compiled is True) if compiled else None
    if fns is None:
        fns = [lambda *a, f=f: [np.asarray(v) for v in f(*a)] for f in (step, jac)]
    return fns[0], fns[1], keep


def _compiled(functions, build=True):
    """``functions`` compiled into one shared object in ``cosim/`` of the build cache
    (:func:`toolbox.fmi.compiled.shared_object`) and wrapped by
    :class:`~toolbox.fmi.compiled.CFunction`, or None without a C compiler (or, ``build``
    False, when it is not built yet)."""
    import ctypes

    from toolbox.errors import UserError
    from toolbox.fmi.compiled import CFunction, shared_object
    from toolbox.resources import cache_dir

    options = {"with_header": False}

    def source():
        gen = ca.CodeGenerator("along.c", options)
        for f in functions:
            gen.add(f)
        return gen.dump()

    # the cache is looked up by the serialized functions (CasADi's code generator makes the
    # same C from the same functions, options and version), half the cost of generating it
    key = "\0".join([ca.__version__, repr(options), *(f.serialize() for f in functions)])
    try:
        built = shared_object("along", source, cache_dir("cosim"), _CFLAGS, build=build,
                              what="the step and Jacobians along the motion", key=key)
    except UserError:
        return None
    if built is None:
        return None
    lib = ctypes.CDLL(str(built.path))
    return [CFunction(lib, f) for f in functions]


def _trajectory(step, m, steps):
    """States ``S_k`` (rows, ``k = 0 .. steps - 1``) and outputs ``z_k`` of the noise-free
    loop from the initialization."""
    S = np.empty((steps, m.initial_state.size))
    z = np.empty((steps, len(m.outputs)))
    S[0] = m.initial_state
    e = np.zeros(m.n_noise)
    for k in range(steps):
        nxt, zk = step(S[k], e, m.parameters)
        z[k] = zk.ravel()
        if k + 1 < steps:
            S[k + 1] = nxt.ravel()
    return S, z


def _relevant_states(A, C):
    """Indices of the states that influence the outputs (structurally, through A)."""
    n = A.shape[0]
    keep = set(np.nonzero(np.any(C != 0, axis=0))[0])
    frontier = list(keep)
    while frontier:
        i = frontier.pop()
        for j in np.nonzero(A[i] != 0)[0]:
            if j not in keep:
                keep.add(j)
                frontier.append(j)
    return sorted(int(i) for i in keep) if n else []
