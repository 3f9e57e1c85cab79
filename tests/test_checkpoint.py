"""Orbax checkpoint of the complete train state: a restored run continues bit-identically."""

from pathlib import Path

import jax
import numpy as np
import pytest

from tapjax import checkpoint
from tapjax.errors import TapjaxError
from tapjax.train import advance

from .conftest import TINY


def _leaves_equal(a, b):
  return all(
    np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
  )


def test_resume_from_checkpoint_matches_uninterrupted(tiny_compiled, tmp_path):
  seeds = np.array([0, 1], np.int32)
  ref = tiny_compiled.init(seeds)
  for k in range(4):
    ref, _ = advance(tiny_compiled, TINY, ref, k * TINY.chunk_steps)

  states = tiny_compiled.init(seeds)
  for k in range(2):
    states, _ = advance(tiny_compiled, TINY, states, k * TINY.chunk_steps)
  checkpoint.save(tmp_path / "ckpt", 2 * TINY.chunk_steps, states)
  del states
  fresh = tiny_compiled.init(seeds)
  restored, step = checkpoint.restore_latest(tmp_path / "ckpt", fresh)
  assert step == 2 * TINY.chunk_steps
  for k in range(2, 4):
    restored, _ = advance(tiny_compiled, TINY, restored, k * TINY.chunk_steps)
  assert _leaves_equal(restored, ref)


def test_missing_and_mismatched_checkpoints_are_clear_errors(tiny_compiled, tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)  # relative paths, as users type them (orbax wants absolute ones)
  like = tiny_compiled.init(np.array([0], np.int32))
  with pytest.raises(TapjaxError, match="no checkpoint found in"):
    checkpoint.restore_latest(Path("nothing"), like)
  checkpoint.save(Path("ckpt"), 20, like)
  restored, step = checkpoint.restore_latest(Path("ckpt"), like)
  assert step == 20 and _leaves_equal(restored, like)
  other = tiny_compiled.init(np.array([0, 1], np.int32))  # 2 seeds: every shape differs
  with pytest.raises(TapjaxError, match="does not match this run"):
    checkpoint.restore(Path("ckpt"), 20, other)
