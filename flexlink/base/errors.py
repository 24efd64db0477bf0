"""The kinds of failure, kept apart so that every front end can tell them apart.

- ``InputError``: the user asked for something invalid (a flag, a field of the
  configuration, an argument of a public function). Its message names the
  field and the value; ``field`` holds the dotted configuration key when
  there is one (``"mpc.horizon"``), so that the command line can name its
  flag and the explorer can mark its input. Exit status 2.
- ``NumericalError``: valid input on which a computation failed: Newton did
  not converge, an LQR is not well posed, a closed loop diverged or was lost.
  It carries a ``status``. Exit status 1.
- ``OutputError``: the operating system refused a file (no space left, not a
  directory, a name too long, no permission). It names the path and the
  reason. Exit status 1.

``InputError`` is a ``ValueError``, so that ``except ValueError`` keeps
working for callers that do not care about the distinction.
"""


class InputError(ValueError):
    """Invalid input; the message names the field and the value. ``field``: the configuration key (or keys),
    or None; ``source``: where the value came from when the message starts with it (a flag, a file)."""

    def __init__(self, message, field=None, source=None):
        super().__init__(message)
        self.field = field
        self.source = source

    def __reduce__(self):  # a worker process sends it back whole
        return type(self), (str(self), self.field, self.source)


class NumericalError(RuntimeError):
    """A computation on valid input failed; ``status`` names how (e.g. ``"max_iter"``)."""

    def __init__(self, status, message):
        super().__init__(f"{status}: {message}")
        self.status = status
        self.detail = message

    def __reduce__(self):
        return type(self), (self.status, self.detail)


class OutputError(RuntimeError):
    """A file could not be written or read; the message names the path and the reason."""

    def __init__(self, path, reason):
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason

    def __reduce__(self):
        return type(self), (self.path, self.reason)
