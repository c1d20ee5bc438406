"""The points of a sweep: the cartesian product of the ``--vary`` values, each a derived
design (the base design's merged TOML tables with the varied values written in).

The first ``--vary`` changes slowest, the last fastest (row-major order). Each point carries a
stable hash of its derived tables, so that a result can be traced to the exact design that
produced it and a resumed sweep recognises the points it already has.
"""

import copy
import hashlib
import itertools
import json
import math
from dataclasses import dataclass

from toolbox.design import load_design_dict, parse_design
from toolbox.errors import DesignError, UserError
from toolbox.sweep.spec import MAX_POINTS, SEED, assign, coerce_values, lookup


@dataclass(frozen=True)
class Point:
    """One point of a sweep.

    Attributes
    ----------
    index : int
        Position in the sweep's row-major order (0-based).
    values : dict
        Varied key -> value at this point, in ``--vary`` order.
    raw : dict
        The derived design's TOML tables.
    path : str
        The base design's file (for messages).
    seed : int or None
        The Monte Carlo seed when ``seed`` is varied.
    design_hash : str
        :func:`design_hash` of ``raw``.
    """

    index: int
    values: dict
    raw: dict
    path: str
    seed: int | None
    design_hash: str


def canonical_json(obj):
    """Key-sorted compact JSON; the same tables always give the same text."""
    # TOML dates and times have no JSON form; their ISO text is canonical enough.
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, default=str)


def design_hash(raw):
    """SHA-256 (hex) of the canonical JSON of a design's tables."""
    return hashlib.sha256(canonical_json(raw).encode()).hexdigest()


def resolve_varies(raw, path, varies):
    """Check each vary's key against the design and convert its values to the key's type.

    A key that exists in the base design is known to be valid (the base design validates);
    a key absent from it (an optional key such as ``filters[0].discretization``) is checked by
    validating the base design with that key set to its first value.

    Parameters
    ----------
    raw : dict
        The base design's merged tables.
    path : str
        The base design's file.
    varies : sequence of Vary

    Returns
    -------
    tuple of Vary

    Raises
    ------
    UserError
        Naming the key and what was expected.
    """
    keys = [v.key for v in varies]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise UserError(parameter="vary", key=repeated[0], message=f"given more than once; expected each key once")
    out = []
    for vary in varies:
        if vary.is_seed:
            out.append(vary)
            continue
        current = lookup(raw, vary)
        vary = coerce_values(vary, current)
        if current is None:
            probe = copy.deepcopy(raw)
            assign(probe, vary.path, vary.values[0])
            try:
                parse_design(probe, path)
            except DesignError as exc:
                if exc.key == vary.key:
                    raise UserError(parameter="vary", key=vary.key, message=f"{exc}") from None
                raise
        out.append(vary)
    return tuple(out)


def build_points(raw, path, varies):
    """The cartesian product of the varies' values as derived designs.

    Parameters
    ----------
    raw : dict
        The base design's merged tables.
    path : str
    varies : sequence of Vary
        As returned by :func:`resolve_varies`.

    Returns
    -------
    list of Point
    """
    total = math.prod(len(v.values) for v in varies)
    if total > MAX_POINTS:
        raise UserError(parameter="vary", message=f"{' x '.join(str(len(v.values)) for v in varies)} = {total} "
                        f"points; expected at most {MAX_POINTS} per sweep")
    points = []
    for index, combo in enumerate(itertools.product(*(v.values for v in varies))):
        derived = copy.deepcopy(raw)
        seed = None
        for vary, value in zip(varies, combo):
            if vary.key == SEED:
                seed = value
            else:
                assign(derived, vary.path, value)
        points.append(Point(index=index, values={v.key: c for v, c in zip(varies, combo)},
                            raw=derived, path=str(path), seed=seed,
                            design_hash=design_hash(derived)))
    return points


def load_base(ref):
    """The base design's tables, validated: ``(raw, path, design)``."""
    raw, path = load_design_dict(ref)
    return raw, str(path), parse_design(raw, path)
