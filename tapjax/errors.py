"""User-facing errors: one line that says what was wrong and what is valid."""

import os
from pathlib import Path


class TapjaxError(ValueError):
  """Bad user input or an unusable file; the CLI prints it as one line, no traceback."""


class Interrupted(Exception):
  """SIGINT/SIGTERM stopped a run after it saved a checkpoint; ``signum`` says which."""

  def __init__(self, message: str, signum: int):
    super().__init__(message)
    self.signum = signum


def check_out_dir(path: str | Path, flag: str = "--out") -> Path:
  """``path`` as a Path, or a one-line error, before any work, if it cannot become the output
  directory: it (or a folder above it) is a file, or the nearest existing folder is not
  writable."""
  path = Path(path)
  for where in (path, *path.parents):
    if not where.exists():
      continue
    if not where.is_dir():
      which = f"{path} is a file" if where == path else f"{path}: {where} is a file"
      raise TapjaxError(
        f"{flag} {which}, not a directory; give a directory for the outputs (made if missing)"
      )
    if not os.access(where, os.W_OK | os.X_OK):
      raise TapjaxError(f"{flag} {path}: {where} is not writable; give a writable directory")
    break
  return path
