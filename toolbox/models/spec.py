"""The shape every FMU-able model shares: named, unit-carrying variables plus CasADi functions.

A :class:`ModelSpec` is what :mod:`toolbox.fmi` turns into C code and a modelDescription.xml,
and what the in-process Python evaluation uses. It is the single source of truth for a model.

Continuous-time models give ``f(x, u, p) -> dx/dt`` and ``h(x, u, p) -> y``; the FMU
integrates ``f`` with fixed-step RK4 inside ``doStep``. Discrete-time models give
``f(x, u, p) -> x_next`` (one communication step) and ``h``.

Optional extensions (all off by default, used by the encoder):

* ``noise``: variables the FMU runtime draws as independent standard-normal samples from a
  seeded generator once per communication step (``seed`` names the Integer parameter that
  seeds it). ``f`` and ``h`` then take ``(x, u, p, w)``; a model that also needs the
  communication step size takes ``(x, u, p, w, dt)`` with ``dt`` [s]. The number of
  arguments of ``f`` tells which (3, 4 or 5). ``noise_scales`` may name, per noise
  variable, the parameter that scales it (the sample changes nothing while that parameter
  is 0); when every one of them is 0 the runtime draws nothing (the draws cost more than
  the rest of an encoder's step), so a model with its noise switched off costs no
  random numbers.
* ``x0``: ``(u, p) -> x`` initial state computed from the inputs and parameters at the end
  of initialization (instead of the states' start values).
* ``delay``: the name of a parameter [s] by which the runtime delays every input (linear
  interpolation in the recorded input history; the first value is held before the start).
* ``Variable.choices``: the only allowed values of a parameter (checked like min/max).
* ``switches``: parameters each of which switches an effect off at the value 0 (the
  encoder's cyclic-error amplitude, backlash width, noise levels, missed-count rate). While
  all of them are 0 the FMU evaluates a variant of ``f`` and ``h`` generated without those
  effects, shown to give the same doubles (``docs/fmus.md``, "Zero-effect variants").

Discrete-time models are Mealy machines: at communication point ``t_k`` the outputs are
``y_k = h(x_k, u_k, p[, w_k])`` and ``doStep`` makes ``x_{k+1} = f(x_k, u_k, p[, w_k])``.
"""

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Variable:
    """One model variable.

    Attributes
    ----------
    name : str
        FMI variable name.
    unit : str
        SI unit (``"rad"``, ``"m"``, ``"N.m"``, ``"1"``...).
    description : str
    start : float
        Start value (parameters: default value; states: initial value).
    min, max : float or None
        Allowed range (parameters are checked against it at initialization).
    type : {"Real", "Integer"}
    choices : tuple of float or None
        The only allowed values (parameters), e.g. ``(1, 2, 4)``.
    """

    name: str
    unit: str = "1"
    description: str = ""
    start: float = 0.0
    min: float | None = None
    max: float | None = None
    type: str = "Real"
    choices: tuple | None = None


@dataclass(frozen=True)
class ModelSpec:
    """A model's variables and equations.

    Attributes
    ----------
    name : str
        Model identifier (FMU modelIdentifier and C prefix).
    description : str
    time : {"continuous", "discrete"}
    states, inputs, outputs, parameters : tuple of Variable
    f : casadi.Function
        ``(x, u, p) -> dx/dt`` (continuous) or ``x_next`` (discrete).
    h : casadi.Function
        ``(x, u, p) -> y``.
    direct_feedthrough : bool
        Whether any output depends on inputs at the same instant.
    references : tuple of str
        Citations for equations and parameter values.
    noise : tuple of Variable
        Standard-normal samples drawn per communication step (see the module docstring).
    x0 : casadi.Function or None
        ``(u, p) -> x`` initial state; ``None`` uses the states' start values.
    delay : str or None
        Name of the parameter giving the input delay [s].
    seed : str or None
        Name of the Integer parameter seeding the noise generator.
    noise_scales : tuple of str
        Per noise variable, the parameter whose value 0 makes the sample irrelevant
        (empty: always draw).
    switches : tuple of str
        Parameters whose value 0 switches an effect off (see the module docstring).
    """

    name: str
    description: str
    time: str
    states: tuple
    inputs: tuple
    outputs: tuple
    parameters: tuple
    f: object
    h: object
    direct_feedthrough: bool = False
    references: tuple = field(default_factory=tuple)
    noise: tuple = field(default_factory=tuple)
    x0: object = None
    delay: str | None = None
    seed: str | None = None
    noise_scales: tuple = field(default_factory=tuple)
    switches: tuple = field(default_factory=tuple)
