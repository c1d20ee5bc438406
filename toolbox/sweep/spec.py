"""``--vary KEY=VALUES``: which value of a design a sweep changes, and over what.

Keys
----
A key is a dotted path into the design's TOML tables (after ``base`` is merged), with
``[i]`` (0-based) indexing arrays and arrays of tables::

    filters[0].cutoff_hz          sampling.rate_hz          joints[2].resolution_rad
    analysis.configuration[1]     filters[1].lowpass_order  robot.parameters.l_m

and the pseudo-key ``seed``, the random seed of a Monte Carlo evaluation.

Values
------
``start:stop:n``
    ``n`` values evenly spaced from ``start`` to ``stop`` inclusive (``numpy.linspace``).
``log:start:stop:n``
    ``n`` values evenly spaced in log scale (``numpy.geomspace``; ``start, stop > 0``).
``a,b,c``
    The listed values (numbers, or strings such as ``matched,tustin``); one value is a list
    of one.

A value keeps the type of the key it replaces: an integer key (``lowpass_order``,
``seed``) takes integers only, a real key takes numbers, a string key strings.
"""

import math
import re
from dataclasses import dataclass

import numpy as np

from toolbox.design import EXTENSION_SECTIONS
from toolbox.errors import UserError

#: The pseudo-key of the Monte Carlo seed; not a design value.
SEED = "seed"

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_SEGMENT = re.compile(rf"({_NAME})((?:\[\d+\])*)$")
_INDEX = re.compile(r"\[(\d+)\]")
#: Tables whose keys are free names (any key validates), so only existing keys can be varied;
#: the same holds for the sections the design keeps verbatim (EXTENSION_SECTIONS).
FREE_FORM_TABLES = {("robot", "parameters"), ("robot", "expressions")}
_EXAMPLES = "filters[0].cutoff_hz, sampling.rate_hz, analysis.configuration[1] or seed"


@dataclass(frozen=True)
class Vary:
    """One swept key and its values.

    Attributes
    ----------
    key : str
        The dotted key as written (``filters[0].cutoff_hz``).
    path : tuple
        Table names (str) and array indices (int) from the top of the design.
    values : tuple
        The values, in the key's type (int, float, str or bool).
    text : str
        The ``--vary`` argument as given.
    """

    key: str
    path: tuple
    values: tuple
    text: str

    @property
    def is_seed(self):
        return self.key == SEED



#: Most points of one sweep (and values of one --vary): a typo in a count must not ask
#: for billions of derived designs.
MAX_POINTS = 100_000

def parse_key(key):
    """Split a dotted key into table names and array indices.

    Parameters
    ----------
    key : str
        E.g. ``filters[0].cutoff_hz``.

    Returns
    -------
    tuple
        E.g. ``("filters", 0, "cutoff_hz")``.

    Raises
    ------
    UserError
        If the key is not of the form ``name[i].name...``.
    """
    if not key:
        raise UserError(parameter="vary", message=f"expected KEY=VALUES with a key such as {_EXAMPLES}, "
                        f"found an empty key")
    path = []
    for segment in key.split("."):
        m = _SEGMENT.match(segment)
        if m is None:
            raise UserError(parameter="vary", key=key, message=f"expected a dotted key such as {_EXAMPLES} "
                            f"(0-based [i] indices), found the segment {segment!r}")
        path.append(m.group(1))
        path.extend(int(i) for i in _INDEX.findall(m.group(2)))
    return tuple(path)


def _scalar(key, text):
    """A list item: int, then float, then boolean, else the string itself."""
    s = text.strip()
    for kind in (int, float):
        try:
            v = kind(s)
        except ValueError:
            continue
        if not math.isfinite(v):
            raise UserError(parameter="vary", key=key, message=f"expected finite values, found {s!r}")
        return v
    if s in ("true", "false"):
        return s == "true"
    return s


def _number(key, text, what):
    try:
        v = float(text)
    except ValueError:
        raise UserError(parameter="vary", key=key, message=f"expected a number for {what}, found {text!r}") from None
    if not math.isfinite(v):
        raise UserError(parameter="vary", key=key, message=f"expected a finite number for {what}, found {text!r}")
    return v


def _range(key, body):
    """Values of ``start:stop:n`` or ``log:start:stop:n``."""
    parts = body.split(":")
    log = parts[0] == "log"
    if log:
        parts = parts[1:]
    form = "log:start:stop:n" if log else "start:stop:n"
    if len(parts) != 3:
        raise UserError(parameter="vary", key=key, message=f"expected {form}, found {body!r}")
    start = _number(key, parts[0], "start")
    stop = _number(key, parts[1], "stop")
    try:
        n = int(parts[2])
    except ValueError:
        raise UserError(parameter="vary", key=key, message=f"expected an integer count n >= 1 in {form}, "
                        f"found {parts[2]!r}") from None
    if not 1 <= n <= MAX_POINTS:
        raise UserError(parameter="vary", key=key, message=f"expected a count n in 1..{MAX_POINTS} in {form}, "
                        f"found {n}")
    if log:
        if start <= 0 or stop <= 0:
            raise UserError(parameter="vary", key=key, message=f"log spacing needs start > 0 and stop > 0, "
                            f"found {start:g} and {stop:g}")
        values = np.geomspace(start, stop, n)
    else:
        values = np.linspace(start, stop, n)
    # Endpoints exactly as written: geomspace returns exp(log(x)), a few ulps off.
    values[0] = start
    values[-1] = stop if n > 1 else start
    return tuple(float(v) for v in values)


def parse_values(key, body):
    """The values of one ``--vary`` right-hand side (see the module docstring).

    Returns
    -------
    tuple
        Floats for ranges; ints, floats, bools or strings for lists (converted to the key's
        type by :func:`coerce_values`).
    """
    if not body.strip():
        raise UserError(parameter="vary", key=key, message=f"expected values after '=' (start:stop:n, "
                        f"log:start:stop:n or a,b,c), found nothing")
    if ":" in body:
        return _range(key, body)
    items = body.split(",")
    if any(not item.strip() for item in items):
        raise UserError(parameter="vary", key=key, message=f"expected a comma-separated list a,b,c, found an empty "
                        f"item in {body!r}")
    return tuple(_scalar(key, item) for item in items)


def parse_vary(text):
    """Parse one ``--vary KEY=VALUES`` argument (keys not yet checked against a design).

    Parameters
    ----------
    text : str
        E.g. ``filters[0].cutoff_hz=10:200:20`` or ``seed=0,1,2``.

    Returns
    -------
    Vary

    Raises
    ------
    UserError
        On malformed syntax, naming the key and the expected form.
    """
    if "=" not in text:
        raise UserError(parameter="vary", message=f"expected KEY=VALUES (e.g. filters[0].cutoff_hz=10:200:20), "
                        f"found {text!r}")
    key, body = text.split("=", 1)
    key = key.strip()
    path = parse_key(key)
    values = parse_values(key, body)
    if key == SEED:
        values = _integers(key, values)
        if any(v < 0 for v in values):
            raise UserError(parameter="vary", key="seed", message=f"expected non-negative integer seeds, found "
                            f"{[v for v in values if v < 0][:3]}")
    if len(set(values)) != len(values):
        raise UserError(parameter="vary", key=key, message=f"expected distinct values, found repeats in {body!r}")
    return Vary(key=key, path=path, values=values, text=text)


def _integers(key, values):
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise UserError(parameter="vary", key=key, message=f"an integer key; expected integers, found {v!r}")
        if isinstance(v, float):
            r = round(v)
            # A log range over integers lands a few ulps off them (geomspace).
            if not math.isclose(v, r, rel_tol=1e-9, abs_tol=1e-9):
                raise UserError(parameter="vary", key=key, message=f"an integer key; the values include {v!r}, "
                                f"not an integer (choose n so the range steps by whole numbers)")
            v = r
        out.append(int(v))
    return tuple(out)


def lookup(raw, vary):
    """The current value at ``vary.path`` in the design tables, checking the path.

    Parameters
    ----------
    raw : dict
        The design's merged TOML tables.
    vary : Vary

    Returns
    -------
    object
        The value, or ``None`` when the last name is absent from an existing table whose keys
        the design validation checks (an optional key that takes its default, such as
        ``filters[0].discretization``).

    Raises
    ------
    UserError
        Naming the key and what the design holds there.
    """
    node = raw
    where = ""
    for depth, part in enumerate(vary.path):
        last = depth == len(vary.path) - 1
        if isinstance(part, int):
            if not isinstance(node, list):
                raise UserError(parameter="vary", key=vary.key, message=f"{where} is not an array; expected a key "
                                f"without [{part}]")
            if part >= len(node):
                raise UserError(parameter="vary", key=vary.key, message=f"{where} has {len(node)} entries "
                                f"(indices 0..{len(node) - 1}), found index {part}")
            node = node[part]
            where = f"{where}[{part}]"
            continue
        if not isinstance(node, dict):
            raise UserError(parameter="vary", key=vary.key, message=f"{where} is an array; expected an index "
                            f"{where}[i] before .{part}")
        if part not in node:
            here = where or "the design"
            known = sorted(node)
            if (not last or depth == 0 or vary.path[0] in EXTENSION_SECTIONS
                    or tuple(vary.path[:depth]) in FREE_FORM_TABLES):
                raise UserError(parameter="vary", key=vary.key, message=f"{here} has no key {part!r}; expected one "
                                f"of {known}")
            return None
        node = node[part]
        where = f"{where}.{part}" if where else part
    if isinstance(node, (dict, list)):
        kind = "a table" if isinstance(node, dict) else "an array"
        hint = f"{where}[0]" if isinstance(node, list) else f"{where}.<name>"
        raise UserError(parameter="vary", key=vary.key, message=f"{where} is {kind}; expected a single value "
                        f"such as {hint}")
    return node


def coerce_values(vary, current):
    """Convert a vary's values to the type of the value they replace.

    Parameters
    ----------
    vary : Vary
    current : object or None
        The design's value at the key (see :func:`lookup`); ``None`` keeps the parsed types.

    Returns
    -------
    Vary
        With converted values.
    """
    if current is None:
        return vary
    if isinstance(current, bool):
        bad = [v for v in vary.values if not isinstance(v, bool)]
        if bad:
            raise UserError(parameter="vary", key=vary.key, message=f"a true/false key; expected true,false, "
                            f"found {bad[0]!r}")
        values = vary.values
    elif isinstance(current, int):
        values = _integers(vary.key, vary.values)
    elif isinstance(current, float):
        bad = [v for v in vary.values if isinstance(v, (bool, str))]
        if bad:
            raise UserError(parameter="vary", key=vary.key, message=f"a number key (now {current!r}); expected "
                            f"numbers, found {bad[0]!r}")
        values = tuple(float(v) for v in vary.values)
    elif isinstance(current, str):
        bad = [v for v in vary.values if not isinstance(v, str)]
        if bad:
            raise UserError(parameter="vary", key=vary.key, message=f"a string key (now {current!r}); expected "
                            f"strings, found {bad[0]!r}")
        values = vary.values
    else:
        raise UserError(parameter="vary", key=vary.key, message=f"cannot vary a value of type "
                        f"{type(current).__name__}")
    if len(set(values)) != len(values):
        raise UserError(parameter="vary", key=vary.key, message=f"expected distinct values, found repeats after "
                        f"conversion: {list(values)}")
    return Vary(vary.key, vary.path, values, vary.text)


def assign(raw, path, value):
    """Set ``value`` at ``path`` in ``raw`` in place (the path was checked by :func:`lookup`)."""
    node = raw
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
