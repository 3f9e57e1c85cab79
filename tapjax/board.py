"""TensorBoard event files of a run: what metrics.csv and evals.csv hold, as means over seeds.

The CSVs stay the record (a resume, a report and the tests read them); these files are for
watching a run live with ``tensorboard --logdir RUN_DIR``. Written with tensorboardX (a small
writer with no TensorFlow), one writer per run directory: a sweep's points each get their own,
so TensorBoard shows them as separate runs. Host-side code, called between jitted chunks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tapjax import rundir

LOG_DIR = rundir.TENSORBOARD


class Board:
  """Event writers for groups of members: ``groups`` holds each run directory and the slice of
  members (grid point x seeds, point-major) whose outputs go there."""

  def __init__(self, groups: list[tuple[Path, slice]], resume_step: int | None = None):
    from tensorboardX import SummaryWriter

    # A resume purges what a stopped run wrote after its checkpoint (TensorBoard drops events
    # at steps >= purge_step), so the curves continue without a doubled stretch.
    purge = None if resume_step is None else resume_step + 1
    self._groups = [
      (SummaryWriter(str(out / LOG_DIR), purge_step=purge), members) for out, members in groups
    ]

  def chunk(self, step: int, metrics: dict[str, np.ndarray]) -> None:
    """One chunk's metrics (each ``[members]``): ``train/NAME`` = the mean over a group's
    seeds. Non-finite values (no update yet, no completed episode yet) are left out."""
    for writer, members in self._groups:
      for name, values in metrics.items():
        v = np.asarray(values, np.float64)[members]
        v = v[np.isfinite(v)]
        if v.size:
          writer.add_scalar(f"train/{name}", float(v.mean()), step)

  def evaluation(self, step: int, returns: np.ndarray) -> None:
    """Evaluation returns (``[members]``, each a mean over its episodes): ``eval/return_mean``,
    ``_min`` and ``_max`` over a group's seeds."""
    for writer, members in self._groups:
      r = np.asarray(returns, np.float64)[members]
      for stat in ("mean", "min", "max"):
        writer.add_scalar(f"eval/return_{stat}", float(getattr(r, stat)()), step)
      writer.flush()

  def close(self) -> None:
    for writer, _ in self._groups:
      writer.close()
