"""Agents: factories returning pure functions (``Agent``), registered by name."""

from tapjax.agents.base import Agent, TargetParams
from tapjax.errors import TapjaxError

ALGOS = ("td3", "d4pg")


def make_agent_networks(config, obs_dim: int, action_dim: int):
  """The actor-critic networks ``config.algo`` needs: TD3 twin scalar critics, D4PG one
  categorical critic with ``config.num_atoms`` logits."""
  from tapjax.networks import make_networks

  num_critics, critic_out = (1, config.num_atoms) if config.algo == "d4pg" else (2, 1)
  return make_networks(
    obs_dim, action_dim, config.hidden, num_critics, critic_out, config.matmul_dtype
  )


def make_agent(config, networks) -> Agent:
  """Builds the agent named by ``config.algo``."""
  if config.algo == "td3":
    from tapjax.agents import td3

    return td3.make_td3(config, networks)
  if config.algo == "d4pg":
    from tapjax.agents import d4pg

    return d4pg.make_d4pg(config, networks)
  raise TapjaxError(f"unknown algo {config.algo!r}; valid: {', '.join(ALGOS)}")


__all__ = ["ALGOS", "Agent", "TargetParams", "make_agent", "make_agent_networks"]
