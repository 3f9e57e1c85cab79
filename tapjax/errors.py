"""User-facing errors: one line that says what was wrong and what is valid."""


class TapjaxError(ValueError):
  """Bad user input or an unusable file; the CLI prints it as one line, no traceback."""
