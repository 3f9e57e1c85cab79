"""Plots deviation_steps.csv: per-step largest |port - dm_control| of a few parts, both modes.

.venv/bin/python experiments/quadruped_port/plot_deviation.py   # writes deviation.png
"""

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
PARTS = ("hinge_vel", "torso_velocity", "force_torque", "reward")


def main() -> None:
  with open(HERE / "deviation_steps.csv") as f:
    rows = list(csv.DictReader(f))
  fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
  for ax, mode in zip(axes, ("resynced", "free"), strict=True):
    steps = [int(r["step"]) for r in rows if r["mode"] == mode]
    for part in PARTS:
      values = [max(float(r[part]), 1e-9) for r in rows if r["mode"] == mode]
      ax.semilogy(steps, values, lw=0.7, label=part)
    ax.set_title(f"{mode}: largest |MJX port - dm_control| per step")
    ax.set_xlabel("control step (0.02 s)")
  axes[0].set_ylabel("absolute difference")
  axes[1].legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(HERE / "deviation.png", dpi=110)


if __name__ == "__main__":
  main()
