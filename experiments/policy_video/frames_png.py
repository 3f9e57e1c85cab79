"""Three frames of an mp4 side by side as a PNG: ``python frames_png.py VIDEO.mp4 OUT.png``."""

import sys

import imageio_ffmpeg
import matplotlib.image
import numpy as np


def frames_side_by_side(path: str, picks: int = 3) -> np.ndarray:
  """Frames 0, the middle and the last of the video at ``path``, as one [H, 3 W, 3] image."""
  reader = imageio_ffmpeg.read_frames(path)
  meta = next(reader)
  w, h = meta["size"]
  frames = [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader]
  index = np.linspace(0, len(frames) - 1, picks).round().astype(int)
  return np.concatenate([frames[i] for i in index], axis=1)


if __name__ == "__main__":
  matplotlib.image.imsave(sys.argv[2], frames_side_by_side(sys.argv[1]))
