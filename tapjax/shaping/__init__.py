"""Shaping methods, one module per family, one registry. See ``tapjax.shaping.base``.

Adding a method is one module (a ``make`` returning a ``Method``, and its checks) plus one line
in ``METHODS``.
"""

from tapjax.errors import TapjaxError
from tapjax.shaping import dpbrs, hurl, pbrs, priors
from tapjax.shaping.base import Column, Entry, Method, Shaped, Shaper, ShapingInput, bind

METHODS: dict[str, Entry] = {
  "base": pbrs.BASE,
  "tap-self": pbrs.TAP_SELF,
  "tap-same": pbrs.TAP_SAME,
  "tap-cross": pbrs.TAP_CROSS,
  "hurl": hurl.HURL,
  "dpbrs": dpbrs.DPBRS,
}


def get(name: str) -> Entry:
  """The registry entry of ``name``, or a one-line error listing the valid names."""
  if name not in METHODS:
    raise TapjaxError(f"unknown shaping {name!r}; valid: {', '.join(METHODS)}")
  return METHODS[name]


def make_method(config, prior=None) -> Method:
  """The method ``config.shaping`` names, built for ``config`` (and its loaded ``prior``)."""
  entry = get(config.shaping)
  if entry.needs_prior and prior is None:
    raise TapjaxError(f"--shaping {config.shaping} needs a prior (tapjax.shaping.load_prior)")
  return entry.make(config, prior)


def validate(config) -> None:
  """The checks of ``config.shaping``'s own flags, and of ``--prior`` against it."""
  entry = get(config.shaping)
  if entry.needs_prior and not config.prior:
    raise TapjaxError(
      f"--shaping {config.shaping} needs --prior RUN_DIR (a run whose saved target networks "
      "are the potential)"
    )
  if config.prior and not entry.needs_prior:
    users = ", ".join(n for n, e in METHODS.items() if e.needs_prior)
    raise TapjaxError(f"--prior is only used by --shaping {users}, not {config.shaping!r}")
  entry.validate(config)


def load_prior(config):
  """The frozen prior of a run whose method needs one (None otherwise), after the method's
  own check of the prior run (``Entry.check_prior``)."""
  entry = get(config.shaping)
  if not entry.needs_prior:
    return None
  entry.check_prior(config, priors.prior_config(config)[1])
  return (entry.load_prior or priors.load_prior)(config)


__all__ = [
  "METHODS",
  "Column",
  "Entry",
  "Method",
  "Shaped",
  "Shaper",
  "ShapingInput",
  "bind",
  "get",
  "load_prior",
  "make_method",
  "validate",
]
