"""Faults stop a run loudly and keep the last good checkpoint; write failures are one line."""

import errno

import numpy as np
import orbax.checkpoint as ocp
import pytest

from tapjax import checkpoint
from tapjax.errors import TapjaxError
from tapjax.train import Logger, run

from .conftest import TINY_GROUP, tiny

pytestmark = pytest.mark.slow


class _Seen(Logger):
  def __init__(self):
    self.chunks, self.evaluations = [], []

  def chunk(self, step, metrics):
    self.chunks.append((step, np.asarray(metrics["critic_loss"])))

  def evaluation(self, step, returns):
    self.evaluations.append((step, returns.shape))


@TINY_GROUP
def test_nonfinite_params_stop_the_run_and_keep_the_last_good_checkpoint(tmp_path):
  # Adam moves every weight by ~lr in its first update: 1e30 overflows float32 in the next pass.
  out = tmp_path / "run"
  config = tiny(critic_lr=1e30, checkpoint_every=20, out=str(out))
  seen = _Seen()  # a library user's logger hears every chunk, the fatal one included
  with pytest.raises(TapjaxError) as e:
    run(config, loggers=(seen,))
  assert seen.evaluations == [(0, (1,))]
  assert [step for step, _ in seen.chunks] == [20, 40]
  assert np.isnan(seen.chunks[0][1]).all() and not np.isfinite(seen.chunks[1][1]).all()
  message = str(e.value)
  assert message.startswith("non-finite loss or params (NaN/inf) at step 40 in seed(s) 0;")
  assert f"last good checkpoint: step 20 in {out / 'checkpoints'}" in message
  assert checkpoint.steps(out / "checkpoints") == [20]  # the diverged state was not saved
  assert len(message.splitlines()) == 1


@TINY_GROUP
def test_no_space_left_while_checkpointing_is_one_line_and_keeps_the_old_one(
  tiny_compiled, tmp_path, monkeypatch
):
  state = tiny_compiled.init(np.array([0], np.int32))
  checkpoint.save(tmp_path, 20, state)

  def full_disk(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")

  monkeypatch.setattr(ocp.CheckpointManager, "save", full_disk)
  with pytest.raises(TapjaxError, match=r"cannot write checkpoint 40 to .*No space left on device"):
    checkpoint.save(tmp_path, 40, state)
  monkeypatch.undo()
  assert checkpoint.steps(tmp_path) == [20]
  checkpoint.restore(tmp_path, 20, state)
