"""Several encoders in one discrete-time ModelSpec: one per joint of a robot.

Each channel runs the equations of :func:`toolbox.models.encoder.encoder` unchanged (they
are composed, not rewritten), with its own parameters ``<name>_<i>`` (``lines_1``,
``offset_2``, ...), its own state and its own three noise samples. Two parameters are
shared, because the FMU runtime has one of each: ``delay`` (the input delay of every
channel) and ``seed`` (the one noise generator).

Inputs ``position_<i>``, ``velocity_<i>``; outputs ``counts_<i>`` (Integer) and
``position_measured_<i>``. Same Mealy semantics as the single encoder.
"""

import casadi as ca

from toolbox.models.encoder import encoder
from toolbox.models.spec import ModelSpec, Variable

SHARED = ("delay", "seed")


def _suffixed(variables, i):
    return tuple(Variable(f"{v.name}_{i + 1}", v.unit, f"{v.description} (joint {i + 1})",
                          v.start, v.min, v.max, v.type, v.choices) for v in variables)


def encoder_bank(n=3, kind="revolute"):
    """``n`` encoders of joint type ``kind`` in one model.

    Parameters
    ----------
    n : int
        Number of channels (joints).
    kind : {"revolute", "prismatic"}

    Returns
    -------
    ModelSpec
        ``encoder_bank<n>`` (revolute) or ``linear_encoder_bank<n>``.
    """
    one = encoder(kind)
    per = [v for v in one.parameters if v.name not in SHARED]
    shared = [v for v in one.parameters if v.name in SHARED]
    nx, nu, nw = len(one.states), len(one.inputs), len(one.noise)
    x = ca.SX.sym("x", n * nx)
    u = ca.SX.sym("u", n * nu)
    params = sum((_suffixed(per, i) for i in range(n)), ()) + tuple(shared)
    p = ca.SX.sym("p", len(params))
    w = ca.SX.sym("w", n * nw)
    dt = ca.SX.sym("dt")
    pos = {v.name: k for k, v in enumerate(params)}
    x_next, y, x0 = [], [], []
    for i in range(n):
        # the single encoder's parameter vector, in its own order, for channel i
        pi = ca.vertcat(*[p[pos[v.name if v.name in SHARED else f"{v.name}_{i + 1}"]]
                          for v in one.parameters])
        xi = x[i * nx:(i + 1) * nx]
        ui = u[i * nu:(i + 1) * nu]
        wi = w[i * nw:(i + 1) * nw]
        x_next.append(one.f(xi, ui, pi, wi, dt))
        y.append(one.h(xi, ui, pi, wi, dt))
        x0.append(one.x0(ui, pi))
    # outputs grouped like a row of single encoders: counts_i, position_measured_i
    name = ("encoder_bank" if kind == "revolute" else "linear_encoder_bank") + str(n)
    args, names = [x, u, p, w, dt], ["x", "u", "p", "w", "dt"]
    f = ca.Function(f"{name}_f", args, [ca.vertcat(*x_next)], names, ["x_next"])
    h = ca.Function(f"{name}_h", args, [ca.vertcat(*y)], names, ["y"])
    fx0 = ca.Function(f"{name}_x0", [u, p], [ca.vertcat(*x0)], ["u", "p"], ["x0"])
    return ModelSpec(
        name=name,
        description=f"{n} {kind} incremental encoders (toolbox.models.encoder per channel)",
        time="discrete",
        states=sum((_suffixed(one.states, i) for i in range(n)), ()),
        inputs=sum((_suffixed(one.inputs, i) for i in range(n)), ()),
        outputs=sum((_suffixed(one.outputs, i) for i in range(n)), ()),
        parameters=params, f=f, h=h, direct_feedthrough=True,
        noise=sum((_suffixed(one.noise, i) for i in range(n)), ()),
        x0=fx0, delay="delay", seed="seed", references=one.references,
        noise_scales=tuple(f"{name}_{i + 1}" for i in range(n) for name in one.noise_scales),
        switches=tuple(f"{name}_{i + 1}" for i in range(n) for name in one.switches))
