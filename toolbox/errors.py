"""User-facing errors.

A :class:`UserError` is a mistake in what the user gave us (a design file, a log, an argument).
It is a :class:`ValueError`, so library callers can catch it as one. The CLI prints its
one-line message and exits with status 2, without a traceback.

Library functions name the *parameter* that is wrong (``bandwidth_hz: expected ...``), given
as ``parameter=``; the command line maps parameter names to its flags
(:func:`UserError.for_flag`), so the same mistake reads ``--bandwidth-hz: expected ...`` there.
"""


class UserError(ValueError):
    """A problem with user input; the message names the file or parameter, and what was
    expected.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    parameter : str, optional
        The argument of the library function that is wrong; the message is then prefixed with
        ``"<parameter>: "`` and :attr:`parameter` keeps the name for the command line.
    key : str, optional
        Which part of the argument is wrong (a sweep's ``vary`` key, a scheduler address):
        the prefix is then ``"<parameter> <key>: "``.
    """

    def __init__(self, message="", parameter=None, key=None):
        self.parameter = parameter
        self.key = key
        self.detail = str(message)
        head = f"{parameter} {key}" if parameter and key is not None else parameter
        super().__init__(f"{head}: {message}" if parameter else str(message))

    def for_flag(self, flags):
        """The same error naming a command-line flag instead of the parameter.

        Parameters
        ----------
        flags : mapping
            Parameter name -> flag (``{"bandwidth_hz": "--bandwidth-hz"}``).

        Returns
        -------
        UserError
            ``self`` when the parameter has no flag, else a new error (same class when it
            can be built from a message alone).
        """
        flag = flags.get(self.parameter) if self.parameter else None
        if flag is None:
            return self
        return UserError(self.detail, parameter=flag, key=self.key)


class DesignError(UserError):
    """A design file is invalid."""

    def __init__(self, path, key, message):
        where = f"{path}: {key}: " if key else f"{path}: "
        super().__init__(where + message)
        self.path = str(path)
        self.key = key   # the design key (after UserError's, which names no argument here)
