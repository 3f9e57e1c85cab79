"""Meta-World's own reach-v3, run for tests/test_port_metaworld.py in the metaworld venv.

Meta-World 3.1.1 pins mujoco==3.3.0, so it cannot share tapjax's venv (mujoco 4); the test runs
this script with ``.venv-metaworld/bin/python`` (``make metaworld-venv``) as a subprocess:

  .venv-metaworld/bin/python tests/scripts/metaworld_reach_reference.py OUT.npz \
      [--episodes 6] [--steps 100] [--resets 300] [--seed 0]

It writes OUT.npz with, for ``--episodes`` episodes of ``--steps`` steps (even episodes: uniform
random actions; odd: Meta-World's own scripted SawyerReachV3Policy with Gaussian noise 0.3, so that
successes occur), the state before each step (``pre_*``: qpos, qvel, mocap_pos, mocap_quat,
qacc_warmstart, the previous frame ``_prev_obs`` and the goal), the action and what ``step``
returned (``obs``, ``reward``, ``success``, ``tcp_to_target``); ``--resets`` fresh resets
(``reset_*``: qpos, qvel, obs, goal, obj); and arrays of the env's model (``model_*``). The env
is configured as tapjax's port is (goal observable, a fresh goal per reset):
``_partially_observable = False``, ``_freeze_rand_vec = False``.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

warnings.filterwarnings("ignore")

from metaworld.envs.sawyer_reach_v3 import SawyerReachEnvV3  # noqa: E402
from metaworld.policies.sawyer_reach_v3_policy import SawyerReachV3Policy  # noqa: E402

MODEL_FIELDS = (
  "nq",
  "nv",
  "nu",
  "nbody",
  "ngeom",
  "nmesh",
  "neq",
  "nsite",
  "qpos0",
  "body_mass",
  "body_inertia",
  "body_pos",
  "body_quat",
  "body_ipos",
  "body_iquat",
  "geom_type",
  "geom_size",
  "geom_pos",
  "geom_quat",
  "geom_friction",
  "geom_solref",
  "geom_solimp",
  "geom_margin",
  "geom_condim",
  "geom_contype",
  "geom_conaffinity",
  "jnt_range",
  "dof_damping",
  "dof_armature",
  "actuator_ctrlrange",
  "actuator_gainprm",
  "actuator_biasprm",
  "eq_data",
  "eq_solref",
  "site_pos",
)
OPT_FIELDS = (
  "timestep",
  "iterations",
  "ls_iterations",
  "tolerance",
  "solver",
  "cone",
  "integrator",
)


def make_env() -> SawyerReachEnvV3:
  env = SawyerReachEnvV3()
  env._partially_observable = False
  try:
    del env.sawyer_observation_space  # recomputed with the goal's bounds
  except AttributeError:
    pass
  env._freeze_rand_vec = False
  env._set_task_called = True
  return env


def state(env) -> dict[str, np.ndarray]:
  d = env.data
  return {
    "qpos": d.qpos.copy(),
    "qvel": d.qvel.copy(),
    "mocap_pos": d.mocap_pos.copy(),
    "mocap_quat": d.mocap_quat.copy(),
    "qacc_warmstart": d.qacc_warmstart.copy(),
    "prev_frame": np.asarray(env._prev_obs, np.float64).copy(),
    "goal": np.asarray(env._target_pos, np.float64).copy(),
  }


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("out")
  parser.add_argument("--episodes", type=int, default=6)
  parser.add_argument("--steps", type=int, default=100)
  parser.add_argument("--resets", type=int, default=300)
  parser.add_argument("--seed", type=int, default=0)
  args = parser.parse_args()
  np.random.seed(args.seed)  # reset_model draws with np.random (seeded_rand_vec is False)
  rng = np.random.RandomState(args.seed + 1)
  env = make_env()
  policy = SawyerReachV3Policy()
  out: dict[str, list] = {}

  def add(key, value):
    out.setdefault(key, []).append(np.asarray(value))

  for episode in range(args.episodes):
    obs, _ = env.reset()
    add("episode_obs0", obs)
    for _ in range(args.steps):
      if episode % 2:
        action = np.clip(policy.get_action(obs) + 0.3 * rng.randn(4), -1, 1)
      else:
        action = rng.uniform(-1, 1, 4)
      action = action.astype(np.float32)
      for k, v in state(env).items():
        add(f"pre_{k}", v)
      obs, reward, terminated, truncated, info = env.step(action)
      assert not terminated and not truncated
      add("action", action)
      add("obs", obs)
      add("reward", reward)
      add("success", info["success"])
      add("tcp_to_target", info["near_object"])
      add("post_qpos", env.data.qpos.copy())
  for _ in range(args.resets):
    obs, _ = env.reset()
    add("reset_obs", obs)
    add("reset_qpos", env.data.qpos.copy())
    add("reset_qvel", env.data.qvel.copy())
    add("reset_mocap_pos", env.data.mocap_pos.copy())
    add("reset_qacc_warmstart", env.data.qacc_warmstart.copy())
    add("reset_goal", env._target_pos.copy())
  arrays = {k: np.stack(v) for k, v in out.items()}
  for name in MODEL_FIELDS:
    arrays[f"model_{name}"] = np.asarray(getattr(env.model, name))
  for name in OPT_FIELDS:
    arrays[f"opt_{name}"] = np.asarray(getattr(env.model.opt, name))
  import mujoco

  arrays["mujoco_version"] = np.asarray(mujoco.__version__)
  np.savez(args.out, **arrays)


if __name__ == "__main__":
  main()
