"""Library parameter names -> command-line flags.

Library functions raise :class:`toolbox.errors.UserError` naming their parameter
(``bandwidth_hz: expected ...``); a command runs them inside :func:`flag_errors` so that the
message names the flag the user typed (``--bandwidth-hz: expected ...``).
"""

import contextlib

from toolbox.errors import UserError

#: Parameters whose flag is not ``--`` + the name with dashes.
RENAMED = {"configuration": "--at", "duration_s": "--duration", "mc_duration_s": "--mc-duration"}


def flag(name):
    """The flag of parameter ``name``."""
    return RENAMED.get(name, "--" + name.replace("_", "-"))


@contextlib.contextmanager
def flag_errors(*names):
    """Re-raise a :class:`UserError` about one of ``names`` (parameter names, or option
    tables whose keys are parameter names) with its flag instead."""
    known = set().union(*(set(n) if not isinstance(n, str) else {n} for n in names))
    try:
        yield
    except UserError as exc:
        if exc.parameter in known:
            raise exc.for_flag({exc.parameter: flag(exc.parameter)}) from None
        raise
