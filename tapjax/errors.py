"""User-facing errors: one line that says what was wrong and what is valid."""


class TapjaxError(ValueError):
  """Bad user input or an unusable file; the CLI prints it as one line, no traceback."""


class Interrupted(Exception):
  """SIGINT/SIGTERM stopped a run after it saved a checkpoint; ``signum`` says which."""

  def __init__(self, message: str, signum: int):
    super().__init__(message)
    self.signum = signum
