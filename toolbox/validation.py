"""Validation of every design section, in one place.

:func:`toolbox.design.parse_design` calls the ``check_*`` function of each section; each
raises :class:`~toolbox.errors.DesignError` naming the file, the dotted key and what was
expected. The modules that use a section (the teleoperation loop, the experiment, the plant
models, the synthesis) derive their settings from tables that have passed these checks.

Every size that follows from a design is bounded by a stated limit (:data:`LIMITS`), so that
a typo cannot ask for terabytes: joints, filters, configurations, samples per signal
(``duration_s * rate_hz``), Monte Carlo runs, base-design chains, array nesting,
expression length and depth. ``docs/reliability.md`` lists them with the reasons.

The ``[log]`` section and its sensor keys are validated by :mod:`toolbox.diagnose.log`.
"""

import math
import re

import numpy as np

from toolbox.errors import DesignError, UserError

#: Stated limits of what a design may ask for.
LIMITS = {
    "joints": 32,                   # joints of one robot
    "filters": 64,                  # [[filters]] entries
    "configurations": 10_000,       # rows of analysis.configurations / cosim.configurations
    "samples": 10_000_000,          # duration_s * rate_hz of one simulated signal
    "rate_hz": 1e7,                 # sample rate [Hz]
    "cutoff_ratio": 1e-7,           # smallest cut-off / sample rate
    "resolution_rad": (1e-12, 2 * math.pi),
    "resolution_m": (1e-12, 1.0),
    "runs": 10_000,                 # Monte Carlo runs
    "transfer_function_length": 64,  # coefficients of num or den
    "array_length": 10_000,         # any other array in a design
    "base_depth": 32,               # chain of base designs
    "nesting": 8,                   # arrays inside arrays
    "name_length": 100,             # design, filter, joint and output names
    "seed": 2 ** 32 - 1,
    "substeps": 10_000,             # RK4 substeps per communication step of an FMU
}

#: Names that become file names or table keys: no path separators, no leading dot.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


# ----------------------------------------------------------------------------- typed tables
class Table:
    """Typed access to a TOML table that reports errors with the file and dotted key.

    Parameters
    ----------
    path : str
        The design file (for messages).
    table : dict
    prefix : str
        Dotted key of the table (``""`` for the top level).
    """

    def __init__(self, path, table, prefix):
        self.path, self.table, self.prefix = path, table, prefix
        self.used = set()

    def key(self, name):
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name, message):
        raise DesignError(self.path, self.key(name) if name is not None else self.prefix,
                          message)

    def get(self, name, kind, default=..., check=None, expect=None):
        """The value of ``name`` coerced to ``kind`` (float, int, str, bool, "floats",
        "ints", "strings", "matrix", "tables"); ``check`` must accept it."""
        self.used.add(name)
        if name not in self.table:
            if default is ...:
                self.fail(name, f"missing; expected {expect or getattr(kind, '__name__', kind)}")
            return default
        value = _coerce(self, name, self.table[name], kind)
        if check is not None and not check(value):
            self.fail(name, f"expected {expect}, found {_show(value)}")
        return value

    def number(self, name, default=..., low=None, high=None, strict_low=False, unit="",
               expect=None):
        """A finite number in [low, high] (``strict_low``: > low); ``default`` when absent.
        ``expect`` describes the value in messages."""
        if name not in self.table and default is not ...:
            self.used.add(name)
            return default
        value = self.get(name, float, expect=expect)
        _in_range(self, name, value, low, high, strict_low, unit, expect)
        return value

    def integer(self, name, default=..., low=None, high=None):
        """An integer in [low, high]; ``default`` when absent."""
        if name not in self.table and default is not ...:
            self.used.add(name)
            return default
        value = self.get(name, int)
        _in_range(self, name, value, low, high, False, "", None, "an integer")
        return value

    def sub(self, name, required=True):
        """The sub-table ``name`` as a :class:`Table` (None when optional and absent)."""
        self.used.add(name)
        if name not in self.table:
            if required:
                self.fail(name, "missing table")
            return None
        value = self.table[name]
        if not isinstance(value, dict):
            self.fail(name, f"expected a table, found {type(value).__name__} {_show(value)}")
        return Table(self.path, value, self.key(name))

    def finish(self, allowed_extra=()):
        """Refuse keys that no check read (typos such as ``n_run``)."""
        extra = set(self.table) - self.used - set(allowed_extra)
        if extra:
            bad = sorted(extra)[0]
            known = sorted(self.used | set(allowed_extra))
            self.fail(bad, f"unknown key; expected one of {known}")


def _show(value, limit=60):
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _in_range(t, name, value, low, high, strict_low, unit, expect, noun="a number"):
    unit = f" {unit}" if unit else ""
    below = low is not None and (value <= low if strict_low else value < low)
    above = high is not None and value > high
    if not (below or above):
        return
    if expect is None:
        if low == 0 and strict_low:
            expect = f"a positive {noun.split()[-1]}"
        elif low is not None:
            expect = f"{noun} {'>' if strict_low else '>='} {low:g}"
        else:
            expect = noun
        if high is not None:
            expect += f" and <= {high:g}" if low is not None else f" <= {high:g}"
        expect += unit
    t.fail(name, f"expected {expect}, found {value!r}")


def _array(t, name, value, what):
    if not isinstance(value, list):
        t.fail(name, f"expected an array of {what}, found {type(value).__name__} "
                     f"{_show(value)}")
    if len(value) > LIMITS["array_length"]:
        t.fail(name, f"expected at most {LIMITS['array_length']} entries, found {len(value)}")
    return value


def _coerce(t, name, value, kind):
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            t.fail(name, f"expected a finite number, found {type(value).__name__} "
                         f"{_show(value)}")
        try:
            value = float(value)
        except OverflowError:
            t.fail(name, f"expected a finite number, found an integer of {len(str(value))} "
                         "digits")
        if not math.isfinite(value):
            t.fail(name, f"expected a finite number, found {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            t.fail(name, f"expected an integer, found {type(value).__name__} {_show(value)}")
        return value
    if kind is str:
        if not isinstance(value, str):
            t.fail(name, f"expected a string, found {type(value).__name__} {_show(value)}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            t.fail(name, f"expected true or false, found {_show(value)}")
        return value
    if kind in ("floats", "strings", "ints"):
        single = {"floats": float, "strings": str, "ints": int}[kind]
        what = {"floats": "numbers", "strings": "strings", "ints": "integers"}[kind]
        return tuple(_coerce(t, f"{name}[{i}]", v, single)
                     for i, v in enumerate(_array(t, name, value, what)))
    if kind == "matrix":
        rows = _array(t, name, value, "arrays of numbers")
        if not all(isinstance(r, list) for r in rows):
            t.fail(name, "expected an array of arrays of numbers")
        return tuple(_coerce(t, f"{name}[{i}]", r, "floats") for i, r in enumerate(rows))
    if kind == "tables":
        if not isinstance(value, list) or not all(isinstance(x, dict) for x in value):
            t.fail(name, "expected an array of tables ([[" + t.key(name) + "]])")
        return value
    raise TypeError(kind)


def check_name(value, where, path="<design>"):
    """``value`` if it is a plain name (letters, digits, ``_ . + -``, not starting with a
    dot or a dash, at most ``LIMITS["name_length"]`` characters), else DesignError (a
    plain UserError naming ``where`` when ``path`` is None).

    Names of designs and filters become file names under ``--out``: a path such as
    ``../x`` or ``/abs/x`` would write outside it.
    """
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value) \
            or len(value) > LIMITS["name_length"] or ".." in value:
        message = (f"expected a plain name (letters, digits, '_', '.', '+', '-'; no path "
                   f"separators; at most {LIMITS['name_length']} characters), found "
                   f"{_show(value)}")
        if path is None:
            raise UserError(f"{where}: {message}")
        raise DesignError(path, where, message)
    return value


def check_nesting(value, path, where="", depth=0):
    """Refuse arrays nested deeper than ``LIMITS["nesting"]`` (iteratively: a hostile file
    may nest thousands of levels)."""
    stack = [(value, where, 0)]
    while stack:
        v, key, d = stack.pop()
        if isinstance(v, dict):
            stack.extend((x, f"{key}.{k}" if key else str(k), d) for k, x in v.items())
        elif isinstance(v, list):
            if d >= LIMITS["nesting"]:
                raise DesignError(path, key or None, f"arrays nested more than "
                                  f"{LIMITS['nesting']} levels deep")
            stack.extend((x, key, d + 1) for x in v)


def check_samples(duration_s, rate_hz, where, path="<design>"):
    """``duration_s`` if ``duration_s * rate_hz`` samples fit the stated limit.

    ``path=None`` for a value that does not come from a design file (a function argument
    or a command-line option): the error is then a UserError naming the parameter
    ``where``.
    """
    n = duration_s * rate_hz
    if math.isfinite(n) and n <= LIMITS["samples"] and duration_s > 0:
        return duration_s
    limit = LIMITS["samples"] / rate_hz
    message = (f"{duration_s:g} s at {rate_hz:g} Hz is {n:.3g} samples; expected a positive "
               f"duration of at most {LIMITS['samples']:.0e} samples (<= {limit:g} s)")
    if path is None:
        raise UserError(message, parameter=where)
    raise DesignError(path, where, message)


# ----------------------------------------------------------------------------- [design]
def check_meta(top):
    """``[design]``: name (a plain name) and description."""
    meta = top.sub("design")
    name = check_name(meta.get("name", str, expect="a design name"), "design.name", top.path)
    description = meta.get("description", str, default="")
    meta.finish()
    return name, description


# ----------------------------------------------------------------------------- [robot]
def check_robot(top, builtin, reserved):
    """``[robot]``: kinematics, parameters, expressions and output units.

    ``builtin`` maps built-in robot names to (function, joint types, outputs, parameter
    names); ``reserved`` is the set of names an expression parameter may not take.

    Returns
    -------
    (kinematics, parameters, expressions, output_units)
    """
    robot = top.sub("robot")
    kin = robot.get("kinematics", str, check=lambda v: v in builtin or v == "expressions",
                    expect=f"one of {sorted(builtin) + ['expressions']}")
    params = _robot_parameters(robot, kin, builtin, reserved)
    expressions = {}
    expr = robot.sub("expressions", required=kin == "expressions")
    if expr is not None:
        if kin != "expressions":
            robot.fail("expressions", f"only for kinematics = 'expressions', not {kin!r}")
        for k in expr.table:
            check_name(k, f"robot.expressions.{k}", top.path)
            expressions[k] = expr.get(k, str)
        if not expressions:
            robot.fail("expressions", "expected at least one operational coordinate")
    n_out = len(builtin[kin][2]) if kin in builtin else len(expressions)
    units = robot.get("output_units", "strings", default=("m",) * n_out,
                      check=lambda v: len(v) == n_out and all(u in ("m", "rad") for u in v),
                      expect=f"{n_out} units, each 'm' or 'rad' (one per operational "
                             f"coordinate)")
    robot.finish()
    return kin, params, expressions, tuple(units)


def _robot_parameters(robot, kin, builtin, reserved):
    chk = robot.sub("parameters", required=kin in builtin)
    params = {}
    if chk is None:
        return params
    if kin in builtin:
        needed = builtin[kin][3]
        for p in needed:
            if p not in chk.table:
                chk.fail(p, f"missing; robot {kin!r} needs parameters {list(needed)}")
            params[p] = chk.number(p, low=0, strict_low=True, expect="a positive length [m]")
        chk.finish()
        return params
    for k in chk.table:
        if k in reserved or re.fullmatch(r"q\d+", k):
            chk.fail(k, f"a parameter cannot be named like a joint variable (q1, q2, ..), "
                        f"a function or a constant ({sorted(reserved)})")
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", k):
            chk.fail(k, "expected an identifier (letters, digits, '_')")
        params[k] = chk.get(k, float)
    return params


def check_unused_parameters(path, params, used_names):
    """Expression parameters that no expression uses are most likely typos."""
    for k in params:
        if k not in used_names:
            raise DesignError(path, f"robot.parameters.{k}",
                              f"unknown parameter: no robot.expressions entry uses it "
                              f"(they use {sorted(used_names)})")


def check_kinematics_finite(path, kinematics, configurations):
    """Forward kinematics and Jacobian must be finite at the configurations a design
    names: ``1/(q1 - q1)`` or ``log(0 * q1)`` parse, but give no answer."""
    q = np.atleast_2d(np.asarray(configurations, dtype=float))
    with np.errstate(all="ignore"):
        x = kinematics.forward(q)
        jac = kinematics.jacobian(q)
    for j, name in enumerate(kinematics.output_names):
        for k in range(q.shape[0]):
            if not (np.all(np.isfinite(x[k, j])) and np.all(np.isfinite(jac[k, j]))):
                raise DesignError(path, f"robot.expressions.{name}",
                                  f"not finite at q = {q[k].tolist()} (value {x[k, j]:g}); "
                                  "expected an expression defined there")


# ----------------------------------------------------------------------------- [[joints]]
def check_joints(top, joint_units, joint_factory):
    """``[[joints]]``: names (plain, unique), types and quantization intervals."""
    raw = top.get("joints", "tables", expect="an array of [[joints]] tables")
    if not raw:
        top.fail("joints", "expected at least one [[joints]] table")
    if len(raw) > LIMITS["joints"]:
        top.fail("joints", f"expected at most {LIMITS['joints']} joints, found {len(raw)}")
    joints, seen = [], {}
    for i, jt in enumerate(raw):
        jc = Table(top.path, jt, f"joints[{i}]")
        name = jc.get("name", str, default=f"q{i + 1}")
        check_name(name, f"joints[{i}].name", top.path)
        if name in seen:
            jc.fail("name", f"duplicate joint name {name!r} (also joints[{seen[name]}])")
        seen[name] = i
        jtype = jc.get("type", str, check=lambda v: v in joint_units,
                       expect=f"one of {sorted(joint_units)}")
        unit = joint_units[jtype]
        wrong = "resolution_m" if unit == "rad" else "resolution_rad"
        if wrong in jt:
            jc.fail(wrong, f"a {jtype} joint's resolution is in {unit}: use resolution_{unit}")
        low, high = LIMITS[f"resolution_{unit}"]
        res = jc.number(f"resolution_{unit}", low=low, high=high, unit=unit,
                        expect=f"a positive quantization interval in [{low:g}, {high:g}] "
                               f"{unit}")
        jc.finish()
        joints.append(joint_factory(name, jtype, res))
    return joints


def check_builtin_joints(top, kin, joints, builtin):
    types = builtin[kin][1]
    if len(joints) != len(types):
        top.fail("joints", f"robot {kin!r} has {len(types)} joints, found {len(joints)}")
    for i, (j, t) in enumerate(zip(joints, types)):
        if j.type != t:
            top.fail(f"joints[{i}].type", f"robot {kin!r} joint {i + 1} is {t}, found {j.type}")


# ----------------------------------------------------------------------------- [sampling]
def check_sampling(top):
    sampling = top.sub("sampling")
    rate = sampling.number("rate_hz", low=0, high=LIMITS["rate_hz"], strict_low=True,
                           expect=f"a positive sample rate <= {LIMITS['rate_hz']:g} Hz")
    sampling.finish()
    return rate


# ----------------------------------------------------------------------------- [[filters]]
def check_filter(fc, i, rate_hz, kinds, discretizations, factory):
    """One ``[[filters]]`` entry."""
    nyquist = rate_hz / 2
    name = check_name(fc.get("name", str, default=f"filter{i + 1}"), f"filters[{i}].name",
                      fc.path)
    kind = fc.get("kind", str, check=lambda v: v in kinds, expect=f"one of {list(kinds)}")
    d = fc.integer("derivative_order", low=0, high=4)
    if kind == "transfer_function":
        n_max = LIMITS["transfer_function_length"]
        num = fc.get("num", "floats", check=lambda v: 0 < len(v) <= n_max,
                     expect=f"1..{n_max} numerator coefficients in z, highest power first")
        den = fc.get("den", "floats", check=lambda v: 0 < len(v) <= n_max and v[0] != 0,
                     expect=f"1..{n_max} denominator coefficients in z with a non-zero "
                            "leading one")
        _check_stable(fc, num, den)
        fc.finish()
        return factory(name, kind, d, num=num, den=den)
    n = fc.integer("lowpass_order", low=0, high=10)
    low = LIMITS["cutoff_ratio"] * rate_hz
    cutoff = fc.get("cutoff_hz", float, check=lambda v: low <= v < nyquist,
                    expect=f"a cut-off in [{low:g}, {nyquist:g}) Hz (below Nyquist, at least "
                           f"{LIMITS['cutoff_ratio']:g} of the sample rate)")
    disc = "tustin"
    if kind == "lowpass":
        disc = fc.get("discretization", str, default="matched",
                      check=lambda v: v in discretizations,
                      expect=f"one of {list(discretizations)}")
    fc.finish()
    return factory(name, kind, d, n, cutoff, disc)


def _check_stable(fc, num, den):
    if not any(num):
        fc.fail("num", "expected a non-zero numerator")
    n_num = len(num) - next(i for i, c in enumerate(num) if c != 0)
    if n_num > len(den):
        fc.fail("num", f"expected a proper (causal) filter: at most len(den) = {len(den)} "
                       f"coefficients after leading zeros, found {n_num}")
    poles = np.roots(np.asarray(den, dtype=float)) if len(den) > 1 else np.array([])
    if poles.size and not np.all(np.isfinite(poles)):
        fc.fail("den", "expected denominator coefficients of a moderate range")
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    if radius >= 1.0:
        fc.fail("den", f"expected a stable filter (every pole inside the unit circle), found "
                       f"a pole of magnitude {radius:.6g}")


def check_filter_names(top, filters):
    if len(filters) > LIMITS["filters"]:
        top.fail("filters", f"expected at most {LIMITS['filters']} filters, found {len(filters)}")
    names = [f.name for f in filters]
    if len(set(names)) != len(names):
        top.fail("filters", f"filter names must be unique, found {names}")


# ----------------------------------------------------------------------------- [analysis]
def check_analysis(top, n):
    """``[analysis]``: configuration(s) and an optional joint-error covariance."""
    analysis = top.sub("analysis", required=False)
    configuration, configurations, cov = (0.0,) * n, (), None
    if analysis is None:
        return configuration, configurations, cov
    configuration = analysis.get("configuration", "floats", default=configuration,
                                 check=lambda v: len(v) == n,
                                 expect=f"{n} joint values (rad or m)")
    configurations = analysis.get(
        "configurations", "matrix", default=(),
        check=lambda v: len(v) <= LIMITS["configurations"] and all(len(r) == n for r in v),
        expect=f"at most {LIMITS['configurations']} rows of {n} joint values")
    raw = analysis.get("joint_error_covariance", "matrix", default=None)
    if raw is not None:
        cov = check_covariance(analysis, "joint_error_covariance", raw, n)
    analysis.finish()
    return configuration, configurations, cov


def check_covariance(t, name, rows, n):
    """An n x n symmetric positive semi-definite matrix, not all zero.

    Symmetry is judged relative to the matrix's own scale: covariances in rad^2 are ~1e-8,
    far below an absolute tolerance.
    """
    if len(rows) != n or any(len(r) != n for r in rows):
        t.fail(name, f"expected a {n}x{n} matrix, found rows of lengths "
                     f"{[len(r) for r in rows]}")
    cov = np.array(rows, dtype=float)
    scale = float(np.abs(cov).max())
    if scale == 0.0:
        t.fail(name, "expected a covariance with a positive diagonal, found all zeros [unit^2]")
    if float(np.abs(cov - cov.T).max()) > 1e-9 * scale:
        t.fail(name, "expected a symmetric matrix (C[i][j] = C[j][i] to 1e-9 of its "
                     "largest entry) [unit^2]")
    with np.errstate(all="ignore"):
        eig = np.linalg.eigvalsh((cov + cov.T) / 2)
    if not np.all(np.isfinite(eig)) or eig.min() < -1e-12 * scale:
        t.fail(name, f"expected a positive semi-definite matrix [unit^2], found an eigenvalue "
                     f"{eig.min():.3g}")
    return cov


# ----------------------------------------------------------------------------- [trajectory]
def check_trajectory(top, n, rate_hz, center_default, factory):
    tr = top.sub("trajectory", required=False)
    if tr is None:
        return None
    nyquist = rate_hz / 2
    n_vec = dict(check=lambda v: len(v) == n, expect=f"{n} joint values")
    duration = tr.number("duration_s", low=0, strict_low=True, unit="s")
    check_samples(duration, rate_hz, "trajectory.duration_s", top.path)
    trajectory = factory(
        center=tr.get("center", "floats", default=center_default, **n_vec),
        amplitude=tr.get("amplitude", "floats", **n_vec),
        frequency_hz=tr.get("frequency_hz", float, check=lambda v: 0 < v < nyquist,
                            expect=f"a frequency in (0, {nyquist:g}) Hz"),
        phase_rad=tr.get("phase_rad", "floats", default=(0.0,) * n, **n_vec),
        duration_s=duration)
    tr.finish()
    return trajectory


# ----------------------------------------------------------------------------- extensions
#: keys of ``[experiment]`` by kind: the paper's encoder experiment (no kind) and the free
#: response of a diagnosis design (kind = "free_response")
EXPERIMENT_KEYS = {
    None: ("output", "derivative_orders", "lowpass_orders", "cutoffs_hz",
           "variant_dither_amplitude_rad", "variant_dither_ratio"),
    "free_response": ("kind", "frequency_hz", "damping_ratio", "coulomb", "v_eps",
                      "fit_rate_hz"),
}

TELEOP_KEYS = ("configuration", "Kp", "Kd", "filter", "hand_mass", "hand_stiffness",
               "hand_damping", "path_amplitude", "path_frequency_hz", "path_phase_rad",
               "wall_normal", "wall_distance", "wall_stiffness", "wall_damping")


def _section(top, name):
    return top.sub(name, required=False)


def check_experiment(top, n, rate_hz):
    """``[experiment]``: types and ranges of its keys (by ``kind``)."""
    ex = _section(top, "experiment")
    if ex is None:
        return
    kind = ex.get("kind", str, default=None, check=lambda v: v in EXPERIMENT_KEYS,
                  expect=f"one of {[k for k in EXPERIMENT_KEYS if k]}")
    nyquist = rate_hz / 2
    if kind == "free_response":
        for k in ("frequency_hz", "fit_rate_hz"):
            ex.number(k, default=None, low=0, strict_low=True, unit="Hz")
        for k in ("damping_ratio", "coulomb", "v_eps"):
            ex.number(k, default=None, low=0)
    else:
        ex.get("output", str, default=None)
        for k, high in (("derivative_orders", 4), ("lowpass_orders", 10)):
            ex.get(k, "ints", default=None,
                   check=lambda v, h=high: 0 < len(v) <= 16 and all(0 <= x <= h for x in v),
                   expect=f"1..16 integers in 0..{high}")
        low = LIMITS["cutoff_ratio"] * rate_hz
        ex.get("cutoffs_hz", "floats", default=None,
               check=lambda v: 0 < len(v) <= 16 and all(low <= x < nyquist for x in v),
               expect=f"1..16 cut-offs in [{low:g}, {nyquist:g}) Hz")
        ex.number("variant_dither_amplitude_rad", default=None, low=0, high=math.pi,
                  expect="a dither amplitude in [0, pi] rad")
        ex.number("variant_dither_ratio", default=None, low=0, high=0.5, strict_low=True,
                  expect="f_d / f_s in (0, 0.5]")
    ex.finish()


def check_cosim(top, n, rate_hz):
    """``[cosim]``: Monte Carlo sizes, seeds, durations (sample limit), configurations."""
    cs = _section(top, "cosim")
    if cs is None:
        return
    cs.get("configurations", "matrix", default=None,
           check=lambda v: 0 < len(v) <= LIMITS["configurations"] and all(
               len(r) == n for r in v),
           expect=f"1..{LIMITS['configurations']} rows of {n} joint values [rad or m]")
    cs.integer("n_runs", default=None, low=2, high=LIMITS["runs"])
    cs.integer("noise_runs", default=None, low=1, high=LIMITS["runs"])
    cs.integer("seed", default=None, low=0, high=LIMITS["seed"])
    cs.integer("n_substeps", default=None, low=1, high=LIMITS["substeps"])
    # the master's ordering rule: its values are the kernel's (toolbox/systems/teleop.py)
    cs.get("ordering", str, default=None)
    for k in ("duration_s", "noise_duration_s"):
        d = cs.number(k, default=None, low=0, strict_low=True, unit="s")
        if d is not None:
            check_samples(d, rate_hz, f"cosim.{k}", top.path)
    for k in ("noise_path_amplitude", "noise_path_frequency_hz"):
        cs.get(k, "floats", default=None, check=lambda v: len(v) == 3,
               expect="an array of 3 finite numbers")
    for k in ("noise_kd", "noise_cutoffs_hz"):
        cs.get(k, "floats", default=None, check=lambda v: 0 < len(v) <= 64,
               expect="1..64 numbers")
    cs.finish()


def check_teleop(top):
    """``[teleop]``: a table of known keys holding numbers, arrays of 3 or a filter name
    (ranges and cross-checks: :func:`toolbox.systems.teleop.teleop_config`)."""
    t = _section(top, "teleop")
    if t is None:
        return
    t.get("filter", str, default=None)
    for k in ("configuration", "path_amplitude", "path_frequency_hz", "path_phase_rad",
              "wall_normal"):
        t.get(k, "floats", default=None, check=lambda v: len(v) == 3,
              expect="an array of 3 finite numbers")
    for k in TELEOP_KEYS:
        if k not in t.used:
            t.number(k, default=None)
    t.finish()


def check_controller(top):
    """``[controller]``: a PD position controller; ``kp`` > 0 and ``gain`` > 0 (a
    negative or zero loop gain has no stable closed loop to replay)."""
    c = _section(top, "controller")
    if c is None:
        return
    c.get("kind", str, default="pd", check=lambda v: v == "pd", expect="'pd'")
    c.number("kp", low=0, strict_low=True)
    c.number("kv", low=0)
    c.number("gain", default=1.0, low=0, strict_low=True)
    c.get("velocity", str, default="central", check=lambda v: v in ("central", "backward"),
          expect="'central' or 'backward'")
    c.finish()


def check_dynamics(top):
    """``[dynamics]``: finite numbers (each model's ranges: :func:`plant_parameters`)."""
    d = _section(top, "dynamics")
    if d is None:
        return
    for k in list(d.table):
        d.get(k, float)
    d.finish()


#: ``[synthesis]`` keys whose range this module knows; the synthesis commands check the
#: full option list (unknown keys included)
SYNTHESIS_INTEGERS = {"seed": (0, LIMITS["seed"]), "mc_samples": (0, 100_000_000),
                      "mc_steps": (0, 100_000_000), "max_order": (1, 12), "order": (1, 12),
                      "derivative_order": (0, 4), "cosim_runs": (0, LIMITS["runs"]),
                      "cosim_along_runs": (0, LIMITS["runs"])}


def check_synthesis(top, rate_hz):
    """``[synthesis]``: a table; a plain ``filter_name``; seeds and counts in range; every
    frequency below the design's sample-rate limit."""
    s = _section(top, "synthesis")
    if s is None:
        return
    if "filter_name" in s.table:
        check_name(s.get("filter_name", str), "synthesis.filter_name", top.path)
    for k, (low, high) in SYNTHESIS_INTEGERS.items():
        s.integer(k, default=None, low=low, high=high)
    for k, v in s.table.items():
        if k.endswith("_hz") and not isinstance(v, bool) and isinstance(v, (int, float)):
            s.number(k, low=0, high=rate_hz / 2, strict_low=True, unit="Hz")
        elif isinstance(v, float):
            s.number(k)
    s.finish(allowed_extra=set(s.table))


def check_extension_types(top, names):
    """Every extension section present must be a table."""
    for name in names:
        if name in top.table:
            top.sub(name)
