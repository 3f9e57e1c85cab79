"""Members sharded over devices (2 forced CPU devices in a subprocess) and the process split."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tapjax import parallel
from tapjax.errors import TapjaxError

pytestmark = pytest.mark.slow


def test_device_count_divides_the_members():
  assert parallel.choose_devices(0, 10, 4) == 2  # all that divide: 2 of 4
  assert parallel.choose_devices(0, 8, 4) == 4
  assert parallel.choose_devices(0, 7, 4) == 1
  assert parallel.choose_devices(2, 10, 4) == 2
  with pytest.raises(TapjaxError, match="--devices 4 does not divide the 10 members"):
    parallel.choose_devices(4, 10, 4)
  with pytest.raises(TapjaxError, match="--devices 3: only 2 local device"):
    parallel.choose_devices(3, 6, 2)


def test_processes_split_the_seeds():
  assert parallel.process_share(0, 10, parallel.Process(0, 2)) == (0, 5)
  assert parallel.process_share(100, 10, parallel.Process(1, 2)) == (105, 5)
  with pytest.raises(TapjaxError, match="--seeds 10 is not divisible by the 3 processes"):
    parallel.process_share(0, 10, parallel.Process(2, 3))


def test_single_process_without_a_job(monkeypatch):
  for name in (*parallel.ENV_VARS, "SLURM_JOB_ID"):
    monkeypatch.delenv(name, raising=False)
  assert parallel.initialize() == parallel.Process(0, 1)


def test_sharded_run_equals_unsharded_and_resumes_on_one_device():
  """4 members (2 sweep points x 2 seeds) sharded over 2 forced CPU devices equal the same
  members on one device, member by member (1e-5: each device runs a batch of 2 instead of
  4, and XLA:CPU's kernels round by batch size); a checkpoint of the sharded run restored on
  one device continues as the sharded run does."""
  script = Path(__file__).parent / "scripts" / "sharded_vs_unsharded.py"
  env = os.environ | {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
  done = subprocess.run(
    [sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=600
  )
  assert done.returncode == 0, done.stderr[-2000:]
  result = json.loads(done.stdout.strip().splitlines()[-1])
  assert result["devices"] == [0, 1]
  assert result["sharded_vs_unsharded"] <= 1e-5
  assert result["resumed_on_1_vs_sharded"] <= 1e-5
  assert result["members_differ"] > 1e-3
  assert result["steps"] == [80] * 4
