"""How well HuRL-MC's fitted heuristic tracks Monte-Carlo returns (a check, not a test).

    PYTHONPATH=. .venv/bin/python experiments/hurl_heuristic/fit_check.py [PRIOR_RUN] [TASK]

Fits h for 2 target seeds from every saved snapshot of PRIOR_RUN (default: the committed
cartpole_balance TD3 Base run, which saved its target networks at 100k only: one snapshot), then
rolls out the prior seed that feeds target seed 0 at each snapshot (one episode, no noise, a
fresh initial state) and compares h with that episode's discounted returns on the labelled
steps, and with the prior's own V_prior at that snapshot; with several snapshots, also over all
their states pooled (does h rank states of policies of different quality?).
"""

import sys
import time
from pathlib import Path

import jax
import numpy as np

from tapjax.config import TrainConfig
from tapjax.envs import make_env
from tapjax.shaping import load_prior, priors
from tapjax.shaping.heuristics import label_steps, make_rollout
from tapjax.shaping.priors import load_targets, prior_agent, snapshot_steps

prior_dir = sys.argv[1] if len(sys.argv) > 1 else "experiments/cartpole_balance_td3/runs/base"
task = sys.argv[2] if len(sys.argv) > 2 else "cartpole_balance"
config = TrainConfig(task=task, shaping="hurl", prior=prior_dir, seeds=2)
t = time.time()
prior = load_prior(config)
print(
  f"load_prior (rollouts + fit, compile included): {time.time() - t:.1f} s; snapshots "
  f"{snapshot_steps(Path(prior_dir))}; final fit MSE per seed: {np.round(prior.fit_loss, 3)}"
)
_, prior_config = priors.prior_config(config)  # the prior run's config; nothing restored
env = make_env(task, config.episode_length)
agent = prior_agent(prior_config)
k = prior.prior_seeds[0]
rollout = jax.jit(make_rollout(env, agent.act, 1, 0.0, config.gamma))
n = label_steps(config.episode_length, config.gamma)
h_params = jax.tree.map(lambda x: x[0], prior.params)
pooled_h, pooled_g = [], []
for step in snapshot_steps(Path(prior_dir)):  # one noise-free episode per snapshot
  _, targets, _ = load_targets(prior_dir, step)
  obs, g, _ = rollout(jax.tree.map(lambda x: x[k], targets.actor), jax.random.PRNGKey(7))
  obs, g = obs[:n], np.asarray(g[:n])
  h = np.asarray(prior.phi(h_params, obs))
  v = np.asarray(agent.value(jax.tree.map(lambda x: x[k], targets), obs))
  pooled_h.append(h)
  pooled_g.append(g)
  print(
    f"snapshot {step} of prior seed {k}, first {n} steps: MC return mean {g.mean():.1f} "
    f"(std {g.std():.1f}); h mean {h.mean():.1f}, RMSE {np.sqrt(np.mean((h - g) ** 2)):.2f}, "
    f"corr {np.corrcoef(h, g)[0, 1]:.3f}; V_prior mean {v.mean():.1f}, "
    f"RMSE {np.sqrt(np.mean((v - g) ** 2)):.2f}"
  )
if len(pooled_g) > 1:
  h, g = np.concatenate(pooled_h), np.concatenate(pooled_g)
  print(
    f"all {len(pooled_g)} snapshots pooled ({len(g)} states): h RMSE "
    f"{np.sqrt(np.mean((h - g) ** 2)):.2f}, corr {np.corrcoef(h, g)[0, 1]:.3f}"
  )
