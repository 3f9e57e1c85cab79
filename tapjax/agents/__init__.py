"""Agents: one module per algorithm, each with ``networks(config, obs_dim, action_dim)`` (the
actor-critic it trains), ``make(config, networks) -> Agent`` (pure functions, see
``tapjax.agents.base``) and ``validate(config)`` (its own rules, one-line errors), registered
by name in ``AGENTS``. Adding an algorithm is its module, one line here and its name in
``tapjax.choices.ALGOS``.
"""

from tapjax.agents import d4pg, sac, td3
from tapjax.agents.base import Agent, TargetParams
from tapjax.choices import ALGOS
from tapjax.errors import TapjaxError

AGENTS = {"td3": td3, "d4pg": d4pg, "sac": sac}


def _module(config):
  if config.algo not in AGENTS:
    raise TapjaxError(f"unknown algo {config.algo!r}; valid: {', '.join(AGENTS)}")
  return AGENTS[config.algo]


def make_agent_networks(config, obs_dim: int, action_dim: int):
  """The actor-critic networks ``config.algo`` trains."""
  return _module(config).networks(config, obs_dim, action_dim)


def make_agent(config, networks) -> Agent:
  """Builds the agent named by ``config.algo``."""
  return _module(config).make(config, networks)


def validate(config) -> None:
  """``config.algo``'s own checks of the config (e.g. D4PG's ``--policy-freq 1``)."""
  _module(config).validate(config)


__all__ = [
  "AGENTS",
  "ALGOS",
  "Agent",
  "TargetParams",
  "make_agent",
  "make_agent_networks",
  "validate",
]
