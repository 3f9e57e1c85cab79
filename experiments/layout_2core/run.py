"""Which layout of this machine's 2 cores trains the most member-steps per second?

    .venv/bin/python experiments/layout_2core/run.py --group 20   # -> results-20.csv, stdout
    .venv/bin/python experiments/layout_2core/run.py --group 20-bf16
    .venv/bin/python experiments/layout_2core/run.py --group 10   # -> results-10.csv

humanoid_walk, TD3 TAP-Self's end-to-end learning step (one env step + one critic update per
member-step, actor every 2), measured with tapjax's own train chunk (``worker.py``). Every
process of every layout of a group is started first (compiled one at a time, or two pinned
single-threaded ones at once, one per core) and paused (SIGSTOP). Then, ``--rounds`` times, each
layout in turn is resumed alone (SIGCONT) for ``--chunks`` timed chunks per process, after one
dropped chunk (it may span the pause), and paused again; the order of the layouts rotates each
round. A layout's rate in a round is the sum over its processes of members x chunk steps / the
median chunk time. Each layout's ratio to the first layout is taken per round (its neighbours
in time), and reported as the median and range over rounds; a ratio is "resolved" when every
round's ratio is on the same side of 1. Between windows a numpy float32 GEMM (1024^3, the
machine's speed) is sampled and its range printed.

Layouts: ``default`` = one process, XLA's default threading over both cores; ``pinned`` = one
single-threaded process (``--xla_cpu_multi_thread_eigen=false``, ``taskset`` to one core);
``2 pinned`` = two such processes, one per core, each with half the members (members never
read each other, so this is what ``tapjax train --num-processes 2`` runs: tapjax's localhost
multi-process path has no collective in the training step). Replay buffers hold 2e5
transitions per member (not 1e6) so that every layout of a group fits in memory at once.
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
SINGLE = "--xla_cpu_multi_thread_eigen=false"


@dataclass(frozen=True)
class Proc:
  members: int
  core: int | None  # None: default threading on every core
  dtype: str = "float32"


GROUPS = {  # at most 4 processes of ~3.5 GiB each alive at once (24 GiB machine)
  "20": {
    "default f32": (Proc(20, None),),
    "2 pinned f32": (Proc(10, 0), Proc(10, 1)),
    "default bf16": (Proc(20, None, "bfloat16"),),
  },
  "20-bf16": {
    "2 pinned f32": (Proc(10, 0), Proc(10, 1)),
    "2 pinned bf16": (Proc(10, 0, "bfloat16"), Proc(10, 1, "bfloat16")),
  },
  "10": {
    "default f32": (Proc(10, None),),
    "2 pinned f32": (Proc(5, 0), Proc(5, 1)),
    "pinned f32": (Proc(10, 0),),
  },
}


class Worker:
  def __init__(self, proc: Proc, task: str, chunk_steps: int, log: Path):
    self.proc = proc
    env = dict(os.environ)
    cmd = [sys.executable, str(HERE / "worker.py"), "--task", task, "--members", str(proc.members)]
    cmd += ["--matmul-dtype", proc.dtype, "--chunk-steps", str(chunk_steps)]
    if proc.core is not None:
      env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {SINGLE}".strip()
      cmd = ["taskset", "-c", str(proc.core), *cmd]
    self.out = log.open("w")
    self.popen = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=self.out, text=True)
    self.ready_line = ""

  def line(self) -> str:
    text = self.popen.stdout.readline()
    if not text:
      raise RuntimeError(f"worker {self.proc} exited: see {self.out.name}")
    return text.strip()

  def wait_ready(self) -> None:
    while not (text := self.line()).startswith("ready"):
      pass
    self.ready_line = text

  def signal(self, sig) -> None:
    self.popen.send_signal(sig)


def gemm_gflops() -> float:
  a = np.random.default_rng(0).standard_normal((1024, 1024), dtype=np.float32)
  a @ a
  t0 = time.perf_counter()
  for _ in range(10):
    a @ a
  return 10 * 2 * 1024**3 / (time.perf_counter() - t0) / 1e9


def main() -> None:
  parser = argparse.ArgumentParser()
  parser.add_argument("--group", choices=sorted(GROUPS), default="20")
  parser.add_argument("--task", default="humanoid_walk")
  parser.add_argument("--rounds", type=int, default=4)
  parser.add_argument("--chunks", type=int, default=2)
  parser.add_argument("--chunk-steps", type=int, default=20)
  parser.add_argument("--out", type=Path, default=None)
  args = parser.parse_args()
  layouts = GROUPS[args.group]
  logs = Path(os.environ.get("TMPDIR", "/tmp")) / "layout_2core"
  logs.mkdir(exist_ok=True)
  workers: dict[str, list[Worker]] = {}
  t_start = time.time()
  for name, procs in layouts.items():
    group = []
    for i, proc in enumerate(procs):
      log = logs / f"{args.group}-{name.replace(' ', '_')}-{i}.log"
      group.append(Worker(proc, args.task, args.chunk_steps, log))
    for w in group:  # a layout's processes compile at once (pinned: one per core)
      w.wait_ready()
    for w in group:
      w.signal(signal.SIGSTOP)
    workers[name] = group
    print(f"{name}: ready (" + "; ".join(w.ready_line for w in group) + ")", flush=True)
  rates: dict[str, list[float]] = {name: [] for name in layouts}
  gemm = [gemm_gflops()]
  names = list(layouts)
  try:
    for r in range(args.rounds):
      order = names[r % len(names) :] + names[: r % len(names)]
      for name in order:
        group = workers[name]
        for w in group:
          w.signal(signal.SIGCONT)
        durations = [[] for _ in group]
        # read processes in turn; each must finish 1 dropped + `chunks` timed chunks
        for w, d in zip(group, durations, strict=True):
          w.line()
          while len(d) < args.chunks:
            d.append(float(w.line().split()[1]))
        for w in group:
          w.signal(signal.SIGSTOP)
        pairs = zip(group, durations, strict=True)
        rate = sum(w.proc.members * args.chunk_steps / np.median(d) for w, d in pairs)
        rates[name].append(rate)
        gemm.append(gemm_gflops())
        print(f"round {r} {name}: {rate:.1f} member-steps/s", flush=True)
  finally:
    for group in workers.values():
      for w in group:
        w.signal(signal.SIGCONT)
        w.popen.terminate()
  base = np.asarray(rates[names[0]])
  rows = []
  for name in names:
    x = np.asarray(rates[name])
    ratio = x / base
    resolved = bool(ratio.min() > 1 or ratio.max() < 1) if name != names[0] else True
    rows.append(
      {
        "layout": name,
        "processes": len(layouts[name]),
        "members": sum(p.members for p in layouts[name]),
        "median_member_steps_per_s": round(float(np.median(x)), 1),
        "min": round(float(x.min()), 1),
        "max": round(float(x.max()), 1),
        f"ratio_to_{names[0].replace(' ', '_')}": round(float(np.median(ratio)), 3),
        "ratio_min": round(float(ratio.min()), 3),
        "ratio_max": round(float(ratio.max()), 3),
        "resolved": resolved if name != names[0] else "",
      }
    )
  out = args.out or HERE / f"results-{args.group}.csv"
  with out.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
  print(f"\n{args.rounds} rounds x {args.chunks} chunks of {args.chunk_steps} steps per process")
  print(f"numpy GEMM between windows: {min(gemm):.0f}-{max(gemm):.0f} GFLOP/s")
  for row in rows:
    print(row)
  print(f"wall {time.time() - t_start:.0f} s; wrote {out}")


if __name__ == "__main__":
  main()
