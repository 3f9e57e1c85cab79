"""Does MJX (impl="jax") take DeepMind's dog model now? What it refuses, and who could run it.

For each dm_control dog task (its own model after a reset): what ``mjx.put_model(impl="jax")``
raises, verbatim; every candidate collision pair by geom-type pair (MJX's own enumeration,
``collision_driver.geom_pairs``), marking the type pairs without an MJX (JAX) collision
function and, from the source of the MuJoCo Warp copy that ships inside mujoco-mjx (its
``MJ_COLLISION_TABLE``; warp-lang itself is not installed here, so Warp cannot run), whether
MuJoCo Warp has one; the contacts native MuJoCo makes under random actions, by type pair
(whether the refused pairs ever touch); what ``put_model(impl="warp")`` says here; and, as a
diagnostic, ``put_model`` again with exactly the refused body pairs excluded (``<exclude>``),
to see what would be next (with them excluded it loads, but MJX's JAX backend has no noslip
solver, which dog uses: 4 iterations; it would be silently absent). Prints only; does not
port dog.

Run from the repo root: ``nice .venv/bin/python experiments/suite_ports/dog_check.py``
(about 1 min on 2 idle cores).
"""

from __future__ import annotations

import ast
import collections
import os
from importlib.metadata import version
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402
from dm_control.suite import dog  # noqa: E402
from lxml import etree  # noqa: E402
from mujoco import mjx  # noqa: E402
from mujoco.mjx._src import collision_driver  # noqa: E402

TASKS = ("stand", "walk", "trot", "run", "fetch")
NATIVE_STEPS = 200  # control steps of random actions for the contact census (3 s)


def gname(t) -> str:
  return mujoco.mjtGeom(int(t)).name.removeprefix("mjGEOM_").lower()


def warp_table() -> set[tuple[str, str]]:
  """MuJoCo Warp's collision table, read from its source (warp-lang is not installed)."""
  import mujoco.mjx as mjx_pkg

  path = Path(mjx_pkg.__file__).parent / "third_party/mujoco_warp/_src/collision_driver.py"
  tree = ast.parse(path.read_text())
  for node in ast.walk(tree):
    if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "MJ_COLLISION_TABLE":
      pairs = set()
      for key in node.value.keys:
        a, b = (elt.attr.lower() for elt in key.elts)
        pairs.add((a, b))
      return pairs
  raise RuntimeError("MJ_COLLISION_TABLE not found")


def try_put(m: mujoco.MjModel, impl: str) -> str:
  try:
    mjx.put_model(m, impl=impl)
  except Exception as e:  # noqa: BLE001  recording what MJX raises is the point
    return f"{type(e).__name__}: {e}"
  return "loads"


def native_contacts(env, steps: int) -> collections.Counter:
  rng = np.random.default_rng(0)
  spec = env.action_spec()
  m, d = env.physics.model.ptr, env.physics.data.ptr
  out = collections.Counter()
  for _ in range(steps):
    env.step(rng.uniform(spec.minimum, spec.maximum))
    for c in d.contact[: d.ncon]:
      t1, t2 = sorted((int(m.geom_type[c.geom1]), int(m.geom_type[c.geom2])))
      out[(gname(t1), gname(t2))] += 1
  return out


def excluded_retry(task: str, refused: list[tuple[int, int]], m: mujoco.MjModel) -> str:
  """put_model with the body pairs of the refused geom pairs excluded (a diagnostic copy)."""
  kwargs = {"remove_ball": False} if task == "fetch" else {}
  xml, assets = dog.get_model_and_assets(**kwargs)
  root = etree.XML(xml, etree.XMLParser(remove_blank_text=True))
  contact = root.find("contact")
  if contact is None:
    contact = etree.SubElement(root, "contact")
  bodies = {tuple(sorted((m.geom_bodyid[a], m.geom_bodyid[b]))) for a, b in refused}
  for b1, b2 in sorted(bodies):
    etree.SubElement(contact, "exclude", body1=m.body(b1).name, body2=m.body(b2).name)
  m2 = mujoco.MjModel.from_xml_string(etree.tostring(root).decode(), assets)
  left = sum(
    1
    for g1, g2, _ in collision_driver.geom_pairs(m2)
    if not collision_driver.has_collision_fn(m2.geom_type[g1], m2.geom_type[g2])
  )
  lost = sum(1 for _ in collision_driver.geom_pairs(m)) - sum(
    1 for _ in collision_driver.geom_pairs(m2)
  )
  return (
    f"{len(bodies)} body pairs excluded ({lost} candidate pairs gone, {left} refused left): "
    f"put_model(impl='jax') {try_put(m2, 'jax')}"
  )


def main() -> None:
  print(
    f"mujoco {mujoco.__version__}, mujoco-mjx {version('mujoco-mjx')}, "
    f"dm_control {version('dm_control')}"
  )
  warp = warp_table()
  for task in TASKS:
    env = suite.load("dog", task, task_kwargs={"random": 0})
    env.reset()
    m = env.physics.model.ptr
    o = m.opt
    print(f"== dog_{task}")
    print(
      f"  ngeom {m.ngeom} nbody {m.nbody} nv {m.nv} nu {m.nu}; "
      f"{mujoco.mjtIntegrator(o.integrator).name} {mujoco.mjtCone(o.cone).name} "
      f"{mujoco.mjtSolver(o.solver).name} {o.iterations}/{o.ls_iterations}, "
      f"noslip_iterations {o.noslip_iterations}, timestep {o.timestep}"
    )
    print(f"  mjx.put_model(impl='jax'): {try_put(m, 'jax')}")
    pairs = collections.defaultdict(list)
    for g1, g2, _ in collision_driver.geom_pairs(m):
      t1, t2 = m.geom_type[[g1, g2]]
      pairs[(gname(t1), gname(t2))].append((int(g1), int(g2)))
    refused = []
    print(f"  candidate collision pairs: {sum(map(len, pairs.values()))}, by geom types:")
    for (t1, t2), geoms in sorted(pairs.items(), key=lambda kv: -len(kv[1])):
      jax_ok = collision_driver.has_collision_fn(m.geom_type[geoms[0][0]], m.geom_type[geoms[0][1]])
      if not jax_ok:
        refused += geoms
      names = sorted({m.geom(g).name for p in geoms for g in p})
      tail = f"; geoms {names[:6]}{' ...' if len(names) > 6 else ''}" if not jax_ok else ""
      print(
        f"    ({t1}, {t2}): {len(geoms)}; MJX jax: {'yes' if jax_ok else 'NO'}, "
        f"MuJoCo Warp: {'yes' if (t1, t2) in warp else 'NO'}{tail}"
      )
    census = native_contacts(env, NATIVE_STEPS)
    bad = sum(
      n
      for k, n in census.items()
      if k in {(gname(m.geom_type[a]), gname(m.geom_type[b])) for a, b in refused}
    )
    print(
      f"  native MuJoCo, {NATIVE_STEPS} random-action control steps: contacts by type "
      f"{dict(census)}; of refused type pairs: {bad}"
    )
    print(f"  mjx.put_model(impl='warp') here: {try_put(m, 'warp')}")
    print(f"  diagnostic: {excluded_retry(task, refused, m)}")
    if o.noslip_iterations:
      print(
        f"  also: noslip_iterations {o.noslip_iterations}: MJX (jax) has no noslip solver (no "
        "'noslip' anywhere in mujoco/mjx/_src; put_model accepts it and skips it); MuJoCo "
        "Warp implements it (solver.noslip) for the Euler integrator"
      )


if __name__ == "__main__":
  main()
