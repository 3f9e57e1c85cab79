"""``tapjax eval``: a saved policy's returns equal its run's evals, its video, its errors."""

import csv
import sys

import jax
import numpy as np
import pytest

from tapjax import cli, playback
from tapjax.errors import TapjaxError
from tapjax.shaping import priors
from tapjax.train import run

from .conftest import PAIR_GROUP, tiny

# Its fixture trains the same tiny 2-seed run as test_priors.py's: one xdist group, one worker,
# so the second compile is read from that worker's compilation cache.
pytestmark = [pytest.mark.slow, PAIR_GROUP]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
  """A finished 2-seed run: evals at 0, 40, 80; potentials at 40, 80; a checkpoint at 80."""
  out = tmp_path_factory.mktemp("playback") / "run"
  run(tiny(seeds=2, potential_every=40, out=str(out)))
  return out


def _logged(run_dir, step, seed):
  with (run_dir / "evals.csv").open() as f:
    return [float(r["return"]) for r in csv.DictReader(f) if (r["step"], r["seed"]) == (step, seed)]


def _frames(path):
  """The metadata and the frames [T, H, W, 3] of the video at ``path``, read back by ffmpeg."""
  import imageio_ffmpeg

  reader = imageio_ffmpeg.read_frames(str(path))
  meta = next(reader)
  w, h = meta["size"]
  return meta, np.stack([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader])


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # ffmpeg, exec'd at once
def test_checkpoint_returns_equal_evals_csv_and_the_video_is_its_first_episode(run_dir, tmp_path):
  video = tmp_path / "seed1.mp4"
  argv = [str(run_dir), "--seed", "1", "--video", str(video), "--width", "96", "--height", "64"]
  result = playback.main(argv)
  assert (result["step"], result["seed"]) == (80, 1)  # default: the latest
  assert result["source"] == "online actor of checkpoints/80"
  assert [result["mean"]] == _logged(run_dir, "80", "1")  # bit for bit, as the run scored it
  assert result["returns"].shape == (2,)  # the run's --eval-episodes
  np.testing.assert_allclose(result["video_return"], result["returns"][0], rtol=1e-5)

  meta, frames = _frames(video)
  assert meta["codec"] == "h264" and tuple(meta["size"]) == (96, 64)
  assert meta["fps"] == pytest.approx(100.0)  # cartpole's ctrl_dt is 0.01 s
  assert frames.shape[0] == result["frames"] == 30  # the tiny episode length, no fault
  assert frames.std() > 10  # not blank
  assert len({f.tobytes() for f in frames}) > 1  # not one still image


def test_a_potential_step_gives_the_target_actor_of_the_priors_loader(run_dir):
  config = playback.run_config(run_dir)
  policy = playback.load_policy(run_dir, config, playback.choose_step(run_dir, 40))
  assert policy.source == "target actor of potentials/40"
  _, targets, step = priors.load_targets(run_dir, 40)
  assert step == 40
  for a, b in zip(
    jax.tree.leaves(policy.actor_params), jax.tree.leaves(targets.actor), strict=True
  ):
    np.testing.assert_array_equal(a, b)


def _error(argv, match):
  with pytest.raises(TapjaxError, match=match) as e:
    playback.main([str(a) for a in argv])
  assert "\n" not in str(e.value)


@pytest.fixture
def no_rollout(monkeypatch):
  """Fails the test if anything is restored (every check must come first)."""

  def fail(*args):
    raise AssertionError("restored before the checks")

  monkeypatch.setattr(playback, "load_policy", fail)


def test_bad_input_is_one_line_that_says_what_is_valid(run_dir, tmp_path, no_rollout):
  mp4 = tmp_path / "v.mp4"
  _error([tmp_path], "no config.json there \\(not a tapjax run directory\\)")
  _error([run_dir, "--seed", 2], "the run has 2 seeds \\(valid: 0..1\\)")
  _error([run_dir, "--step", 50], "no checkpoint or potential at step 50; available: 40, 80")
  _error([run_dir, "--episodes", 0], "--episodes must be a positive integer")
  _error([run_dir, "--video", tmp_path / "v.avi"], "must end in .mp4")
  _error([run_dir, "--video", tmp_path / "no" / "v.mp4"], "does not exist")
  _error(
    [run_dir, "--video", mp4, "--width", 15], "--width 15: must be an even number from 16 to 640"
  )
  _error([run_dir, "--video", mp4, "--height", 482], "--height 482: .* from 16 to 480")
  _error([run_dir, "--video", mp4, "--camera", "top"], "valid: fixed, lookatcart, an index 0..1")
  _error([run_dir, "--width", 64], "only with --video")


def test_video_without_imageio_ffmpeg_or_gl_says_what_to_install(
  run_dir, tmp_path, monkeypatch, no_rollout
):
  import mujoco

  argv = [run_dir, "--video", tmp_path / "v.mp4"]
  with monkeypatch.context() as m:
    m.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails
    _error(argv, "needs imageio-ffmpeg: pip install tapjax\\[video\\]")

  def no_gl(*args, **kwargs):
    raise RuntimeError("cannot initialize EGL\nsecond line")

  monkeypatch.setattr(mujoco, "Renderer", no_gl)
  _error(
    argv,
    "needs a working OpenGL .*cannot initialize EGL\\); apt-get install libegl1 libgl1-mesa-dri",
  )
  assert not (tmp_path / "v.mp4").exists()


def test_cli_prints_one_line_and_exits_2(tmp_path, capsys):
  with pytest.raises(SystemExit) as e:
    cli.main(["eval", str(tmp_path)])
  assert e.value.code == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and err.startswith("tapjax: error: ") and "config.json" in err
