"""tapjax.ports.rewards.tolerance against dm_control's rewards.tolerance, every sigmoid."""

import sys

import numpy as np
import pytest

if sys.version_info >= (3, 13):  # the ranges leave dm-control out there (no labmaze wheel)
  pytest.importorskip("dm_control", reason="dm-control is not installed (Python >= 3.13)")
from dm_control.utils import rewards as dm_rewards

from tapjax.ports import rewards

X = np.linspace(-12, 12, 4001)


@pytest.mark.parametrize("sigmoid", rewards.SIGMOIDS)
@pytest.mark.parametrize(
  "bounds,margin,value_at_margin",
  [((0, 0), 1, 0.1), ((1, np.inf), 2, 0.0), ((-0.5, 0.7), 0.5, 0.5), ((0.2, 0.2), 3.0, 0.9)],
)
def test_tolerance_is_dm_controls(sigmoid, bounds, margin, value_at_margin):
  if value_at_margin == 0 and sigmoid not in ("cosine", "linear", "quadratic"):
    with pytest.raises(ValueError, match="value_at_margin must be in"):
      rewards.tolerance(X, bounds, margin, sigmoid, value_at_margin)
    return
  ours = rewards.tolerance(X, bounds, margin, sigmoid, value_at_margin)
  theirs = dm_rewards.tolerance(X, bounds, margin, sigmoid, value_at_margin)
  np.testing.assert_allclose(np.asarray(ours), theirs, atol=2e-6)


def test_zero_margin_is_an_indicator():
  ours = rewards.tolerance(X, (-1, 2), 0.0)
  np.testing.assert_array_equal(np.asarray(ours), dm_rewards.tolerance(X, (-1, 2), 0.0))


def test_bad_arguments_say_what_is_valid():
  with pytest.raises(ValueError, match="unknown sigmoid 'cubic'; valid: gaussian"):
    rewards.tolerance(X, (0, 1), 1.0, "cubic")
  with pytest.raises(ValueError, match="lower <= upper"):
    rewards.tolerance(X, (1, 0), 1.0)
  with pytest.raises(ValueError, match="non-negative"):
    rewards.tolerance(X, (0, 1), -1.0)
