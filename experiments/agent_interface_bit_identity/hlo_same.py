"""Whether two checkouts compile the same optimized HLO for humanoid_walk's train chunk and
evaluation (TD3 TAP-Self, 10 members, chunks of 200), up to instruction and computation names.

    cd /tmp && PYTHONPATH=/tmp/old /work/main/.venv/bin/python \\
      /work/main/experiments/agent_interface_bit_identity/hlo_same.py dump /tmp/hlo_old
    cd /tmp && PYTHONPATH=/work/main /work/main/.venv/bin/python \\
      /work/main/experiments/agent_interface_bit_identity/hlo_same.py dump /tmp/hlo_new
    python3 hlo_same.py compare /tmp/hlo_old /tmp/hlo_new

``dump`` writes each program's optimized HLO text (``compiled.as_text()``) without metadata;
``compare`` drops the source-location tables, masks every ``%name`` and parameter name and
compares the sorted lines, so an instruction-for-instruction identical program with other names
compares equal.
"""

import re
import sys
from pathlib import Path

PROGRAMS = ("train_chunk", "evaluate")


def dump(prefix: str) -> None:
  import jax

  from tapjax.config import TrainConfig, resolve
  from tapjax.plan import make_plan
  from tapjax.trainer import compile_trainer

  config = resolve(
    TrainConfig(
      task="humanoid_walk",
      algo="td3",
      shaping="tap-self",
      seeds=10,
      steps=2000,
      start_steps=200,
      chunk_steps=200,
      eval_every=2000,
      buffer_size=10_000,
      progress=False,
    )
  )
  plan = make_plan(config, prior=None)
  compiled = compile_trainer(plan.trainer)
  abstract = jax.eval_shape(compiled.init, plan.seeds, plan.prior_params)
  inputs = {"train_chunk": (abstract, plan.hp), "evaluate": (abstract,)}
  for name in PROGRAMS:
    text = getattr(compiled, name).lower(*inputs[name]).compile().as_text()
    Path(f"{prefix}_{name}.hlo").write_text(re.sub(r", metadata=\{[^}]*\}", "", text))


def _normal(path: str) -> list[str]:
  lines = Path(path).read_text().splitlines()
  start = next(i for i, line in enumerate(lines) if line.startswith("HloModule"))
  tables = ("FileNames", "FunctionNames", "FileLocations", "StackFrames")
  body = [x for x in lines[start + 1 :] if not re.match(r"^\d+ ", x) and not x.startswith(tables)]
  body = [re.sub(r"%[\w.\-]+", "%X", re.sub(r"stack_frame_id=\d+", "", x)) for x in body]
  return sorted(re.sub(r"([(,]\s*)[\w.\-]+(?=: )", r"\1P", x) for x in body)  # parameters


def compare(a: str, b: str) -> None:
  for name in PROGRAMS:
    same = _normal(f"{a}_{name}.hlo") == _normal(f"{b}_{name}.hlo")
    print(name, "identical up to names" if same else "DIFFERENT")


if __name__ == "__main__":
  {"dump": dump, "compare": compare}[sys.argv[1]](*sys.argv[2:])
