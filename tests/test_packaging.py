"""Packaging facts that a fresh `make venv` relies on: the lock is complete, exact, satisfies
pyproject's ranges, and leaves out warp-lang; MJX's "no warp" lines, and only those, are dropped.
"""

from __future__ import annotations

import pathlib
import tomllib

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from tapjax import envs

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _lock() -> dict[str, str]:
  pins = {}
  for line in (ROOT / "requirements.lock").read_text().splitlines():
    if not line or line.startswith("#"):
      continue
    name, sep, version = line.partition("==")
    assert sep and version, f"requirements.lock line is not an exact pin: {line!r}"
    pins[canonicalize_name(name)] = version
  return pins


def _project() -> dict:
  return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_lock_satisfies_runtime_and_dev_ranges():
  pins = _lock()
  project = _project()
  for spec in project["dependencies"] + project["optional-dependencies"]["dev"]:
    req = Requirement(spec)
    name = canonicalize_name(req.name)
    assert name in pins, f"{req.name} is in pyproject.toml but not in requirements.lock"
    assert req.specifier.contains(pins[name]), f"lock pins {req.name}=={pins[name]}, not {spec}"


def test_lock_leaves_out_warp_and_tapjax():
  pins = _lock()
  assert "warp-lang" not in pins
  assert "tapjax" not in pins


def test_mujoco_held_to_the_tested_minor():
  reqs = {canonicalize_name(r.name): r for r in map(Requirement, _project()["dependencies"])}
  assert not reqs["mujoco"].specifier.contains("4.1.0")
  assert not reqs["mujoco-mjx"].specifier.contains("3.18.0")


def test_warp_absent_lines_dropped_and_nothing_else(capsys):
  with envs._without_warp_absent_lines():
    print("Failed to import warp: No module named 'warp'")
    print("before")
    print("Failed to import mujoco_warp: No module named 'warp'")
    print("Failed to import warp: libcuda.so not found")
    print("after", end="")
  assert capsys.readouterr().out == "before\nFailed to import warp: libcuda.so not found\nafter"
