"""`--matmul-dtype bfloat16`: what runs in bfloat16 (and what stays float32), the layer's
gradient, and seed independence in a bf16 run."""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapjax.networks import MLP, make_networks

from .conftest import TINY_GROUP, tiny
from .helpers import max_abs_diff, member

pytestmark = pytest.mark.xdist_group("matmul_dtype")

BF16_TINY = tiny(matmul_dtype="bfloat16")


def _rounded(tree):
  return jax.tree.map(lambda x: x.astype(jnp.bfloat16).astype(jnp.float32), tree)


def test_bf16_layer_is_the_float32_layer_on_rounded_inputs_and_its_vjp_rounds_the_cotangent():
  """Forward: bf16(x) @ bf16(W) accumulated in float32; backward: dx = bf16(g) @ bf16(W).T and
  dW = bf16(x).T @ bf16(g), each accumulated in float32 (against float64 references)."""
  net32, net16 = MLP((32,), 16), MLP((32,), 16, "bfloat16")
  key = jax.random.PRNGKey(0)
  x = jax.random.normal(key, (64, 12))
  params = net32.init(key, x)["params"]
  assert jax.tree.structure(params) == jax.tree.structure(net16.init(key, x)["params"])
  w0, b0 = params["Dense_0"]["kernel"], params["Dense_0"]["bias"]

  def f64(a):
    return np.asarray(a, np.float64)

  h = np.maximum(f64(_rounded(x)) @ f64(_rounded(w0)) + f64(b0), 0.0)
  w1, b1 = params["Dense_1"]["kernel"], params["Dense_1"]["bias"]
  y = f64(_rounded(h)) @ f64(_rounded(w1)) + f64(b1)
  out = net16.apply({"params": params}, x)
  assert out.dtype == jnp.float32
  np.testing.assert_allclose(out, y, rtol=1e-5, atol=1e-5)

  g = jax.random.normal(jax.random.PRNGKey(1), y.shape)  # cotangent of the output
  grads = jax.grad(lambda p: jnp.sum(net16.apply({"params": p}, x) * g))(params)
  dw1 = f64(_rounded(h)).T @ f64(_rounded(g))
  np.testing.assert_allclose(grads["Dense_1"]["kernel"], dw1, rtol=1e-4, atol=1e-4)
  np.testing.assert_allclose(grads["Dense_1"]["bias"], f64(g).sum(0), rtol=1e-5, atol=1e-5)
  dh = (f64(_rounded(g)) @ f64(_rounded(w1)).T) * (h > 0)
  dw0 = f64(_rounded(x)).T @ f64(_rounded(dh.astype(np.float32)))
  np.testing.assert_allclose(grads["Dense_0"]["kernel"], dw0, rtol=1e-3, atol=1e-3)
  # ...and it is a gradient: within bf16 rounding of the float32 one.
  g32 = jax.grad(lambda p: jnp.sum(net32.apply({"params": p}, x) * g))(params)
  for a, b in zip(jax.tree.leaves(grads), jax.tree.leaves(g32), strict=True):
    assert float(jnp.linalg.norm(a - b) / jnp.linalg.norm(b)) < 0.05


def test_networks_accept_any_batch_shape_in_bf16():
  """Acting on one observation, a few, or a vmapped batch runs (XLA has no bf16 kernel for
  some small dots: they must be upcast, not fail)."""
  nets = make_networks(5, 1, (32, 32), 2, 1, "bfloat16")
  pa, pc = nets.actor_init(jax.random.PRNGKey(0)), nets.critic_init(jax.random.PRNGKey(1))
  for shape in [(5,), (1, 5), (3, 5), (16, 5)]:
    obs = jnp.ones(shape)
    q = jax.jit(nets.critic)(pc, obs, jax.jit(nets.actor)(pa, obs))
    assert q.shape == (2, *shape[:-1]) and bool(jnp.isfinite(q).all())


def _dot_dtypes(jaxpr, scope: str = "") -> list[tuple[str, str, tuple[int, ...], bool]]:
  """(lhs dtype, rhs dtype, both shapes, in a network layer?) of every dot_general in
  ``jaxpr`` and its sub-jaxprs (a sub-jaxpr's names are relative: ``scope`` carries them)."""
  from jax.extend import core as jex_core

  found = []
  for eqn in jaxpr.eqns:
    where = scope + "/" + str(eqn.source_info.name_stack)
    if eqn.primitive.name == "dot_general":
      lhs, rhs = (v.aval for v in eqn.invars)
      shapes = (*lhs.shape, *rhs.shape)
      found.append((str(lhs.dtype), str(rhs.dtype), shapes, "Dense" in where))
    for sub in jex_core.jaxprs_in_params(eqn.params):
      found += _dot_dtypes(sub.jaxpr if hasattr(sub, "jaxpr") else sub, where)
  return found


def _cpu_has_bf16() -> bool:
  """Whether this CPU has bf16 matmul instructions (AVX512-BF16 or AMX-BF16), as the machines
  this project runs on do."""
  try:
    flags = Path("/proc/cpuinfo").read_text().split()
  except OSError:
    return False
  return "avx512_bf16" in flags or "amx_bf16" in flags


@pytest.mark.parametrize("algo", ["td3", "d4pg"])
def test_update_step_matmuls_run_in_bf16(algo):
  """In the jaxpr of the trainer's update step (critic, actor, targets, TAP's potential) every
  layer's matmul takes bf16 inputs, except the 1-wide output layers (TD3's critics, cartpole's
  actor), which stay float32, as do D4PG's matmuls over the atoms; in the compiled CPU
  executable the bf16 dots stay bf16 (XLA's float normalisation could upcast them) and no
  other float32 dot is left."""
  from tapjax import replay as replay_lib
  from tapjax import sweep
  from tapjax.trainer import make_trainer

  config = tiny(matmul_dtype="bfloat16", algo=algo)
  trainer = make_trainer(config)
  ts = jax.eval_shape(trainer.init, np.int32(0))
  stage = replay_lib.stage_init(1, trainer.env.obs_dim, trainer.env.action_dim, ())
  key = jax.ShapeDtypeStruct((2,), np.uint32)

  hp = jax.tree.map(lambda x: x[0], sweep.hparams(config, 1))

  def step(ts, hp, buf, st, k1, k2):
    return trainer.update_step(ts, hp, buf, st, k1, k2, trainer.agent.period - 1)[0]

  dots = _dot_dtypes(jax.make_jaxpr(step)(ts, hp, ts.replay, stage, key, key).jaxpr)
  narrow = [d for d in dots if d[3] and min(d[2]) == 1]  # a 1-wide kernel, cotangent, output
  wide = [d for d in dots if d[3] and min(d[2]) > 1]
  loss = [d for d in dots if not d[3]]  # D4PG: projection, expectations over the atoms
  assert len(wide) >= 10 and all(d[:2] == ("bfloat16", "bfloat16") for d in wide), wide
  assert all(d[:2] == ("float32", "float32") for d in narrow + loss), narrow + loss
  assert bool(loss) == (algo == "d4pg")

  if jax.default_backend() != "cpu" or not _cpu_has_bf16():
    return  # which dots XLA keeps in bf16 is a CPU-backend decision (checked where it matters)
  hlo = jax.jit(step).lower(ts, hp, ts.replay, stage, key, key).compile().as_text()
  types = dict(re.findall(r"%(\S+) = (\w+)\[", hlo))  # every value's element type
  types.update(re.findall(r"%?([\w.\-]+): (\w+)\[", hlo))  # fused computations' parameters
  compiled = []
  for line in hlo.splitlines():
    m = re.search(r"= \w+\[([\d,]*)\]\S* dot\(%(\S+), %(\S+)\)", line)
    if m:
      out = tuple(int(d) for d in m.group(1).split(",") if d)
      compiled.append((types[m.group(2)], types[m.group(3)], out))
  bf16 = [d for d in compiled if d[:2] == ("bf16", "bf16")]
  f32 = [d for d in compiled if d[:2] == ("f32", "f32")]
  assert len(bf16) >= 10, compiled
  assert len(bf16) + len(f32) == len(compiled), compiled
  assert len(f32) <= len(narrow + loss), f32  # only those (XLA may drop unused ones)


def _train(compiled, config, seeds, chunks=3):
  from tapjax.train import advance

  states = compiled.init(np.asarray(seeds, np.int32))
  for k in range(chunks):
    states, _ = advance(compiled, config, states, k * config.chunk_steps)
  return states


@pytest.mark.slow
@TINY_GROUP  # its float32 arm runs tiny_compiled
def test_bf16_seed_inside_vmapped_run_matches_seed_alone_and_differs_from_float32(
  tiny_compiled,
):
  """Seed 2 of a 3-seed bf16 run equals seed 2 trained alone in bf16 (the float32 test's 1e-5
  tolerance, every leaf of the train state), and bf16 really changes the arithmetic: its
  params differ from the float32 run's by more than float32 rounding."""
  from tapjax.train import compile_trainer, make_trainer

  compiled = compile_trainer(make_trainer(BF16_TINY))
  a = member(_train(compiled, BF16_TINY, [0, 1, 2]), 2)
  b = member(_train(compiled, BF16_TINY, [2]), 0)
  assert max_abs_diff(a, b) <= 1e-5
  f32 = member(_train(tiny_compiled, BF16_TINY, [2]), 0)
  assert max_abs_diff(f32.agent.critic_params, b.agent.critic_params) > 1e-4
  # The train state is float32 in both (params, Adam moments, targets, replay).
  assert [x.dtype for x in jax.tree.leaves(b)] == [x.dtype for x in jax.tree.leaves(f32)]
