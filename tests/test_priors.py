"""TAP-Same / TAP-Cross: frozen priors restored from another run's saved target networks."""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest

from tapjax import checkpoint, replay, shaping, sweep
from tapjax.errors import TapjaxError
from tapjax.networks import make_networks
from tapjax.rundir import POTENTIALS as POTENTIALS_DIR
from tapjax.shaping import load_prior
from tapjax.train import make_trainer, run

from .conftest import PAIR_GROUP, tiny

# One xdist worker runs the whole module: its module fixture trains a run.
pytestmark = [pytest.mark.slow, PAIR_GROUP]


def _equal(a, b):
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb, strict=True))


@pytest.fixture(scope="module")
def prior_run(tmp_path_factory):
  """A finished 2-seed TAP-Self run with target networks saved at steps 40 and 80."""
  out = tmp_path_factory.mktemp("prior") / "run"
  result = run(tiny(seeds=2, potential_every=40, out=str(out)))
  return out, result


def _slice(tree, i):
  return jax.tree.map(lambda x: np.asarray(x)[i], tree)


def _same(prior_dir, **overrides):
  return tiny(shaping="tap-same", seeds=3, prior=str(prior_dir), **overrides)


def test_potentials_are_saved_at_the_interval(prior_run):
  out, result = prior_run
  assert checkpoint.steps(out / POTENTIALS_DIR) == [40, 80]
  latest = load_prior(_same(out, prior_seed=0))
  assert latest.step == 80
  final = _slice(result.states.agent.target_params, 0)
  assert _equal(_slice(latest.params, 0), final)
  early = load_prior(_same(out, prior_seed=0, prior_step=40))
  assert not _equal(early.params, latest.params)  # priors of different stages differ


def test_tap_same_trains_with_a_frozen_prior_mapped_seed_i_to_i_plus_1(prior_run, tmp_path):
  out, _ = prior_run
  config = _same(out, prior_step=40, out=str(tmp_path / "same"))
  prior = load_prior(config)
  assert prior.prior_seeds == (1, 0, 1)  # target seed i <- prior seed (i + 1) mod 2
  # Slices 0, 1, 2 are the prior's seeds 1, 0, 1: compare with --prior-seed picks.
  for i, k in enumerate((1, 0, 1)):
    one = load_prior(dataclasses.replace(config, prior_seed=k))
    assert _equal(_slice(prior.params, i), _slice(one.params, 0))

  result = run(config)
  assert _equal(result.states.shaping, prior.params)  # bit-identical after training: frozen
  assert checkpoint.steps(tmp_path / "same" / POTENTIALS_DIR) == [80]  # its own, at the end

  # Rows sampled from a trained seed's buffer are shaped by gamma * Phi(s') - Phi(s), Phi the
  # restored prior's V = min of its twin critics at its actor's action, by hand; per row (the
  # bound method) and in the trainer's own update step (its shaping_mean).
  trainer = make_trainer(config, prior)
  for seed in (0, 2):
    ts = _slice(result.states, seed)
    stage = replay.stage_init(1, 5, 1)  # nothing staged
    k_sample, k_update = jax.random.split(jax.random.PRNGKey(seed))
    batch = replay.sample_n_staged(ts.replay, stage, k_sample, config.batch_size, 1, 0.99)
    np.testing.assert_array_equal(batch.discount_t, np.float32(0.99))  # cartpole: no terminal
    nets = make_networks(5, 1, prior.config.hidden)
    p = _slice(prior.params, seed)

    def phi(obs, p=p, nets=nets):
      return np.asarray(nets.critic(p.critic, obs, nets.actor(p.actor, obs))).min(axis=0)

    by_hand = 0.99 * phi(batch.obs_t) - phi(batch.obs_tm1)
    assert np.abs(by_hand).max() > 1e-3  # a real potential difference, not zero
    hp = jax.tree.map(lambda x: x[0], sweep.hparams(config, 1))
    rows = shaping.bind(trainer.method, ts.shaping, batch, hp).apply({}, ts.agent.updates)
    np.testing.assert_allclose(rows.shaping_t, by_hand, rtol=1e-5, atol=1e-6)
    _, m = jax.jit(trainer.update_step, static_argnums=6)(
      ts, hp, ts.replay, stage, k_sample, k_update, 0
    )
    np.testing.assert_allclose(m["shaping_mean"], by_hand.mean(), rtol=1e-5, atol=1e-6)


def test_prior_without_potential_saves_is_read_from_its_checkpoint(prior_run, tmp_path):
  out, result = prior_run
  old = tmp_path / "old"
  shutil.copytree(out, old)
  shutil.rmtree(old / POTENTIALS_DIR)  # as written before potential saves existed
  prior = load_prior(_same(old, prior_seed=1))
  assert prior.step == 80
  final = _slice(result.states.agent.target_params, 1)
  assert _equal(_slice(prior.params, 0), final)


def test_bad_priors_are_clear_errors_before_any_compile(prior_run, tmp_path):
  out, _ = prior_run
  cases = [
    (
      tiny(shaping="tap-cross", task="playground/pendulum_swingup", prior=str(out)),
      "was trained on cartpole_balance (obs 5, action 1) but playground/pendulum_swingup has obs "
      "3, action 1",
    ),
    (tiny(shaping="tap-same", task="cartpole_swingup", prior=str(out)), "use --shaping tap-cross"),
    (tiny(shaping="tap-cross", prior=str(out)), "use --shaping tap-same"),
    (_same(tmp_path / "nowhere"), "no config.json there"),
    (_same(out, prior_step=60), "no saved potential at step 60; available steps: 40, 80"),
    (_same(out, prior_seed=2), "--prior-seed 2 is out of range: the prior has 2 seeds"),
  ]
  for config, message in cases:
    with pytest.raises(TapjaxError, match=message.replace("(", r"\(").replace(")", r"\)")):
      run(config)
  corrupt = tmp_path / "corrupt"
  shutil.copytree(out, corrupt)
  for f in (corrupt / POTENTIALS_DIR / "80").rglob("*"):
    if f.is_file():
      f.write_bytes(b"garbage")
  with pytest.raises(TapjaxError, match=r"checkpoint 80 .*corrupt/potentials"):
    load_prior(_same(corrupt))


@pytest.mark.parametrize(
  "overrides,message",
  [
    ({"shaping": "tap-same"}, "--shaping tap-same needs --prior RUN_DIR"),
    ({"shaping": "base", "prior": "somewhere"}, "--prior is only used by --shaping tap-same"),
  ],
)
def test_prior_flags_are_validated(overrides, message):
  with pytest.raises(TapjaxError, match=message):
    run(tiny(**overrides))


def test_hurl_trains_with_a_frozen_heuristic_and_anneals_lambda(prior_run, tmp_path):
  """HuRL-MC: a value net fit on rollouts of the prior's snapshots (steps 40 and 80), frozen;
  lam steps up once per epoch (chunk) and reaches 1."""
  out, _ = prior_run
  critic = load_prior(tiny(shaping="hurl", hurl_heuristic="critic", seeds=2, prior=str(out)))
  same = load_prior(tiny(shaping="tap-same", seeds=2, prior=str(out)))
  assert _equal(critic.params, same.params)  # h = V_prior, the same nets as TAP-Same
  config = tiny(
    shaping="hurl",
    seeds=2,
    prior=str(out),
    hurl_mc_episodes=1,
    hurl_mc_fit_steps=50,
    out=str(tmp_path / "hurl"),
  )
  prior = load_prior(config)
  assert prior.step == 80 and prior.prior_seeds == (1, 0)
  assert set(jax.tree.leaves(jax.tree.map(lambda x: x.shape[0], prior.params))) == {2}
  assert "Dense_0" in prior.params["net"] and np.isfinite(prior.fit_loss).all()  # an MLP h
  assert (prior.params["lo"] <= prior.params["hi"]).all()  # and the range it is clipped to
  assert not _equal(_slice(prior.params, 0), _slice(prior.params, 1))  # one fit per seed
  result = run(config)
  assert _equal(result.states.shaping, prior.params)  # bit-identical after training: frozen
  summary = json.loads((tmp_path / "hurl" / "summary.json").read_text())
  assert summary["prior_step"] == 80 and summary["prior_seeds"] == [1, 0]
  np.testing.assert_allclose(summary["heuristic_fit_mse"], prior.fit_loss, rtol=1e-5)
  trained = [r for r in result.metrics if np.isfinite(r["hurl_lambda"])]
  # 3 training chunks of 20 updates = HuRL's 3 epochs: lam_k = 0.7 + 0.3 tanh(k/2 artanh .99)/.99
  lam = [0.7 + 0.3 * np.tanh(k / 2 * np.arctanh(0.99)) / 0.99 for k in range(3)]
  for seed in range(2):
    got = [r["hurl_lambda"] for r in trained if r["seed"] == seed]
    np.testing.assert_allclose(got, lam, rtol=1e-5)
  extra = [r["shaping_mean"] for r in trained]
  assert all(np.isfinite(extra)) and any(e != 0.0 for e in extra[:-2])  # lam < 1: h enters
