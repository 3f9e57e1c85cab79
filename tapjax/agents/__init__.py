"""Agents: factories returning pure functions (``Agent``), registered by name."""

from tapjax.agents.base import Agent, TargetParams
from tapjax.errors import TapjaxError

ALGOS = ("td3", "d4pg")


def make_agent(config, networks, potential) -> Agent:
  """Builds the agent named by ``config.algo``."""
  if config.algo == "td3":
    from tapjax.agents import td3

    return td3.make_td3(config, networks, potential)
  if config.algo == "d4pg":
    from tapjax.agents import d4pg

    return d4pg.make_d4pg(config, networks, potential)
  raise TapjaxError(f"unknown algo {config.algo!r}; valid: {', '.join(ALGOS)}")


__all__ = ["ALGOS", "Agent", "TargetParams", "make_agent"]
