"""Incremental encoder with every measurement effect of the diagnosis catalog, in CasADi.

The encoder samples the joint position ``q`` (and velocity ``v``) at each communication
point ``t_k`` and reports an integer count and the quantized position. The quantization
law, for a revolute joint (``U = 2 pi`` rad per revolution; ``U = 1`` m for a prismatic
one)::

    K      = lines * decoding * gear_ratio / U            counts per rad (or per m)
    counts = floor(K (q_enc - offset))                    rounding = 0 (truncation)
           = floor(K (q_enc - offset) + 1/2)              rounding = 1 (nearest)
    q_meas = counts / K + offset                          [rad] or [m]

so the resolution is ``Delta = 1 / K``. "Truncation" is the floor (towards -inf), which is
what an edge-counting encoder does; truncation towards zero would make the cell around
zero twice as wide.

``q_enc`` is the position the code disk sees, built from the input by the measurement
effects (named as the causes of docs/design.md, "Diagnosis contract"), each switched off by
its default value of zero:

sample_jitter (``jitter_std`` [s])
    The sampling instant is off by ``e ~ N(0, jitter_std^2)``; to first order the disk is
    read at ``q + v e`` (this is what the velocity input is for).
backlash (``backlash`` [rad or m])
    A play of total width ``W`` between joint and disk: ``b_k = clamp(b_{k-1}, q - W/2,
    q + W/2)``, starting at ``b_0 = q_0``.
cyclic_error (``cyclic_amplitude`` [rad or m], ``cyclic_period`` [rad or m],
``cyclic_phase`` [rad])
    ``q_enc = b + A sin(2 pi b / P + phi)`` (eccentricity, disk or scale error, cogging).
additive_noise (``noise_std`` [rad or m])
    White Gaussian noise added to ``q_enc`` *before* quantization, so the counts stay
    integers (a log records counts times the nominal resolution).
missed_counts (``missed_rate`` [1/s])
    At each sample, with probability ``missed_rate * dt`` (saturating at 1; ``dt`` is the
    last communication step, so nothing is missed at the first sample), one count is lost
    in the direction of the last count change; lost counts accumulate.
delay (``delay`` [s])
    The runtime delays both inputs by ``delay`` (linear interpolation in the input history,
    see :mod:`toolbox.models.spec`).

Random effects draw from the FMU runtime's generator seeded by ``seed`` (same seed, same
run). The state is ``[b, lost, c_last, direction]``: the disk position behind the backlash,
the accumulated lost counts, the last raw count and the sign of its last change.
"""

import math

import casadi as ca

from toolbox.models.spec import ModelSpec, Variable

#: the parameters that switch an effect off at 0 (ModelSpec.switches)
SWITCHES = ("cyclic_amplitude", "backlash", "jitter_std", "noise_std", "missed_rate")

_UNITS = {"revolute": ("rad", "rad/s", 2 * math.pi), "prismatic": ("m", "m/s", 1.0)}


def _parameters(kind):
    pos = _UNITS[kind][0]
    per = "revolution" if kind == "revolute" else "metre"
    return (
        Variable("lines", "1", f"signal periods (lines) per {per} of the encoder", 2500,
                 min=1, type="Integer"),
        Variable("decoding", "1", "quadrature decoding: counts per signal period",
                 4, type="Integer", choices=(1, 2, 4)),
        Variable("gear_ratio", "1", "encoder motion per unit of joint motion (> 0)", 1.0,
                 min=1e-12),
        Variable("rounding", "1", "0: truncation (floor), 1: round to nearest", 0,
                 type="Integer", choices=(0, 1)),
        Variable("offset", pos, "joint position at which the count is zero", 0.0),
        Variable("cyclic_amplitude", pos, "cyclic error amplitude A", 0.0, min=0.0),
        Variable("cyclic_period", pos, "cyclic error period P in joint position (> 0)",
                 _UNITS[kind][2], min=1e-12),
        Variable("cyclic_phase", "rad", "cyclic error phase phi", 0.0),
        Variable("backlash", pos, "backlash width W (total play)", 0.0, min=0.0),
        Variable("delay", "s", "latency of the reading", 0.0, min=0.0),
        Variable("jitter_std", "s", "standard deviation of the sampling-instant error", 0.0,
                 min=0.0),
        Variable("noise_std", pos, "standard deviation of white noise before quantization",
                 0.0, min=0.0),
        Variable("missed_rate", "1/s", "rate of lost counts", 0.0, min=0.0),
        Variable("seed", "1", "seed of the noise generator (jitter, noise, missed counts)", 1,
                 min=0, type="Integer"),
    )


def encoder(kind="revolute"):
    """The encoder model (see the module docstring).

    Parameters
    ----------
    kind : {"revolute", "prismatic"}
        Joint type: positions in rad and ``lines`` per revolution, or in m and per metre.

    Returns
    -------
    ModelSpec
        ``encoder`` (revolute) or ``linear_encoder`` (prismatic), discrete time, inputs
        ``position`` [rad or m] and ``velocity`` [rad/s or m/s], outputs ``counts``
        (Integer) and ``position_measured`` [rad or m], direct feedthrough.
    """
    if kind not in _UNITS:
        raise ValueError(f"kind: expected one of {list(_UNITS)}, found {kind!r}")
    pos, vel, per_unit = _UNITS[kind]
    params = _parameters(kind)
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", len(params))
    w = ca.SX.sym("w", 3)
    dt = ca.SX.sym("dt")
    P = {v.name: p[i] for i, v in enumerate(params)}
    K = P["lines"] * P["decoding"] * P["gear_ratio"] / per_unit

    def raw_counts(q_enc):
        return ca.floor(K * (q_enc - P["offset"]) + 0.5 * P["rounding"])

    def disk(b):
        return b + P["cyclic_amplitude"] * ca.sin(
            2 * math.pi * b / P["cyclic_period"] + P["cyclic_phase"])

    q, v = u[0], u[1]
    b, lost, c_last, direction = x[0], x[1], x[2], x[3]
    q_seen = q + v * P["jitter_std"] * w[0]
    half = P["backlash"] / 2
    b_next = ca.fmin(ca.fmax(b, q_seen - half), q_seen + half)
    raw = raw_counts(disk(b_next) + P["noise_std"] * w[1])
    dir_next = ca.if_else(raw > c_last, 1, ca.if_else(raw < c_last, -1, direction))
    uniform = 0.5 * (1 + ca.erf(w[2] / math.sqrt(2)))
    missed = ca.if_else(uniform < P["missed_rate"] * dt, 1, 0)
    lost_next = lost + missed * dir_next
    counts = raw - lost_next
    name = "encoder" if kind == "revolute" else "linear_encoder"
    args, names = [x, u, p, w, dt], ["x", "u", "p", "w", "dt"]
    f = ca.Function(f"{name}_f", args, [ca.vertcat(b_next, lost_next, raw, dir_next)],
                    names, ["x_next"])
    h = ca.Function(f"{name}_h", args, [ca.vertcat(counts, counts / K + P["offset"])],
                    names, ["y"])
    x0 = ca.Function(f"{name}_x0", [u, p], [ca.vertcat(q, 0, raw_counts(disk(q)), 0)],
                     ["u", "p"], ["x0"])
    return ModelSpec(
        name=name,
        description=f"{kind} incremental encoder: quantization (truncation or rounding, "
                    "x1/x2/x4 decoding, gear ratio, offset) with switchable cyclic error, "
                    "backlash, delay, sample jitter, additive noise and missed counts",
        time="discrete",
        states=(Variable("x_disk", pos, "state: disk position behind the backlash"),
                Variable("x_lost", "1", "state: accumulated lost counts"),
                Variable("x_raw", "1", "state: last raw count"),
                Variable("x_direction", "1", "state: sign of the last count change")),
        inputs=(Variable("position", pos, "joint position"),
                Variable("velocity", vel, "joint velocity (used by the sample jitter)")),
        outputs=(Variable("counts", "1", "encoder count", type="Integer"),
                 Variable("position_measured", pos, "quantized position counts / K + offset")),
        parameters=params,
        f=f, h=h, direct_feedthrough=True,
        noise=(Variable("w_jitter", "1", "sampling-instant error / jitter_std"),
               Variable("w_noise", "1", "additive noise / noise_std"),
               Variable("w_missed", "1", "missed-count draw (through the normal CDF)")),
        x0=x0, delay="delay", seed="seed",
        noise_scales=("jitter_std", "noise_std", "missed_rate"),
        switches=SWITCHES,
        references=("J. Colonnese, A. Okamura, quantization propagation (project reference)",))


def linear_encoder():
    """The prismatic encoder: :func:`encoder` ``("prismatic")``."""
    return encoder("prismatic")


def encoder_parameters(kind, resolution, *, lines=1, decoding=1, rounding=0, offset=0.0,
                       **effects):
    """Parameter values of :func:`encoder` that realize a quantization interval.

    The interval is set through the gear ratio, ``gear_ratio = U / (resolution * lines *
    decoding)`` (``U = 2 pi`` rad per revolution, 1 m for a prismatic joint), so that any
    ``resolution`` is exact whatever ``lines`` and ``decoding`` are.

    Parameters
    ----------
    kind : {"revolute", "prismatic"}
        Joint type.
    resolution : float
        Quantization interval Delta [rad or m], > 0.
    lines : int, optional
        Signal periods per revolution (or metre); 1 by default.
    decoding : {1, 2, 4}, optional
        Counts per signal period; 1 by default.
    rounding : {0, 1}, optional
        0 truncation (floor, what an edge-counting encoder does), 1 round to nearest (a
        zero-mean error, as PQN assumes).
    offset : float, optional
        Joint position at which the count is zero [rad or m].
    **effects
        Other encoder parameters (``cyclic_amplitude``, ``backlash``, ``noise_std``, ...), by
        their names in :func:`encoder`.

    Returns
    -------
    dict
        Every parameter of the encoder model, in the model's order, as floats.

    Raises
    ------
    ValueError
        An unknown joint type, a non-positive resolution or an unknown effect name.
    """
    if kind not in _UNITS:
        raise ValueError(f"kind: expected one of {list(_UNITS)}, found {kind!r}")
    try:
        resolution = float(resolution)
    except (TypeError, ValueError):
        resolution = math.nan
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution: expected a positive number [{_UNITS[kind][0]}], "
                         f"found {resolution!r}")
    values = {v.name: float(v.start) for v in _parameters(kind)}
    values.update(lines=float(lines), decoding=float(decoding),
                  gear_ratio=_UNITS[kind][2] / (resolution * lines * decoding),
                  rounding=float(rounding), offset=float(offset))
    for name, value in effects.items():
        if name not in values:
            raise ValueError(f"{name}: expected an encoder parameter, one of {list(values)}")
        values[name] = float(value)
    return values
