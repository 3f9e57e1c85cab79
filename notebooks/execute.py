"""Executes the notebooks and writes them with their outputs (what is committed).

    .venv/bin/python notebooks/execute.py                     # all, full settings, in place
    .venv/bin/python notebooks/execute.py maze.ipynb          # one of them
    .venv/bin/python notebooks/execute.py --quick --out DIR   # TAPJAX_QUICK=1 (small settings)

Each notebook runs in a python3 kernel whose working directory is a new temporary directory, so
the only file written is the executed notebook (a training run a notebook makes is discarded).
A quick run needs ``--out``, a directory or, for one notebook, a ``.ipynb`` path, and never
rewrites the committed notebooks. Cell timings are not recorded, so a re-execution changes only
what the cells print and draw. The kernel does not inherit ``MPLBACKEND`` (the inline backend
draws the plots) nor, in a full run, ``TAPJAX_QUICK``.

Full runs measured 2026-12-18 on the 2-core CPU while other jobs loaded it (load average 4-7):
maze.ipynb 81 s (the whole study, 10 seeds), potentials.ipynb 396 s (of which 74 s compiling and
about 280 s training its 30k-step run); 8 min in all. Quick runs: about 20 s and 100 s (cold
compilation cache).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent
NOTEBOOKS = sorted(HERE.glob("*.ipynb"))


def execute(path: Path, out: Path, quick: bool = False, timeout: int = 3600) -> float:
  """Executes the notebook ``path`` top to bottom and writes it with its outputs to ``out``
  (written only if no cell failed: a failing cell raises ``CellExecutionError``). ``quick`` sets
  ``TAPJAX_QUICK=1`` in the kernel; ``timeout`` is per cell, in seconds. Returns the wall
  seconds of the execution (kernel start included)."""
  nb = nbformat.read(path, as_version=4)
  env = {k: v for k, v in os.environ.items() if k not in ("TAPJAX_QUICK", "MPLBACKEND")}
  if quick:
    env["TAPJAX_QUICK"] = "1"
  t0 = time.perf_counter()
  with tempfile.TemporaryDirectory(prefix="tapjax-notebook-") as cwd:
    client = NotebookClient(
      nb,
      timeout=timeout,
      kernel_name="python3",
      record_timing=False,
      resources={"metadata": {"path": cwd}},
    )
    client.execute(cwd=cwd, env=env)
  seconds = time.perf_counter() - t0
  out.parent.mkdir(parents=True, exist_ok=True)
  nbformat.write(nb, out)
  return seconds


def _targets(paths: list[Path], out: Path | None, quick: bool) -> list[tuple[Path, Path]]:
  if out is None:
    if quick:
      sys.exit("execute.py: --quick needs --out (a quick run never rewrites the notebooks)")
    return [(p, p) for p in paths]
  if out.suffix == ".ipynb":
    if len(paths) != 1:
      sys.exit(f"execute.py: --out {out} is one file, but {len(paths)} notebooks were given")
    pairs = [(paths[0], out)]
  else:
    pairs = [(p, out / p.name) for p in paths]
  if quick and any(dst.resolve() == src.resolve() for src, dst in pairs):
    sys.exit("execute.py: a quick run never rewrites the notebooks; pick another --out")
  return pairs


def main(argv: list[str] | None = None) -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument(
    "notebooks", nargs="*", type=Path, help="paths or names in notebooks/ (default: all)"
  )
  parser.add_argument("--quick", action="store_true", help="TAPJAX_QUICK=1: small settings")
  parser.add_argument("--out", type=Path, help="a directory or .ipynb path (default: in place)")
  args = parser.parse_args(argv)
  paths = [p if p.exists() else HERE / p for p in args.notebooks] or NOTEBOOKS
  for src, dst in _targets(paths, args.out, args.quick):
    seconds = execute(src, dst, quick=args.quick)
    size = dst.stat().st_size / 1000
    print(
      f"{src.name}: executed in {seconds:.0f} s ({'quick' if args.quick else 'full'}), "
      f"{size:.0f} kB -> {dst}",
      flush=True,
    )


if __name__ == "__main__":
  main()
