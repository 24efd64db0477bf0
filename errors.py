"""The two kinds of failure, kept apart so that the command line can tell them apart.

- ``InputError``: the user asked for something invalid (a flag, a field of the
  configuration, an argument of a public function). Its message names the
  field and the value. The command line prints it in one line and exits 2.
- ``NumericalError``: valid input on which a computation failed: Newton did
  not converge, an LQR is not well posed, a closed loop diverged. It carries
  a ``status``. The command line prints the status in one line and exits 1.

``InputError`` is a ``ValueError``, so that ``except ValueError`` keeps
working for callers that do not care about the distinction.
"""


class InputError(ValueError):
    """Invalid input; the message names the field and the value."""


class NumericalError(RuntimeError):
    """A computation on valid input failed; ``status`` names how (e.g. ``"max_iter"``)."""

    def __init__(self, status, message):
        super().__init__(f"{status}: {message}")
        self.status = status
        self.detail = message
