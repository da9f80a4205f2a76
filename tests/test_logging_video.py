"""GIF writing of :mod:`vf_lightning.logging.video` (the evaluate rollouts and the training videos)."""

from __future__ import annotations

import pytest
import torch

from vf_lightning.logging.video import _write_gif, read_gif


def _video(frames: int = 3) -> torch.Tensor:
    """``[T, 3, 8, 10]`` uint8, each frame a different grey level."""
    return torch.stack([torch.full((3, 8, 10), 40 * (t + 1), dtype=torch.uint8) for t in range(frames)])


@pytest.mark.parametrize("fps, milliseconds", [(4, 250), (10, 100), (1, 1000)])
def test_gif_frames_last_one_over_fps_seconds(tmp_path, fps, milliseconds):
    """A GIF at ``fps`` shows each frame for 1000 / fps ms (imageio takes milliseconds, so
    ``duration=1 / fps`` wrote 0 ms: viewers then play the frames as fast as they can)."""
    from PIL import Image

    path = tmp_path / "v.gif"
    _write_gif(path, _video(), fps=fps)
    with Image.open(path) as im:
        assert im.n_frames == 3
        im.seek(1)
        assert im.info["duration"] == milliseconds
        assert im.info.get("loop") == 0  # loops forever
    frames = read_gif(path)
    assert frames.shape == (3, 3, 8, 10) and frames.dtype == torch.uint8
    assert [int(f[0, 0, 0]) for f in frames] == [40, 80, 120]


def test_gif_needs_a_positive_fps(tmp_path):
    with pytest.raises(ValueError, match="fps must be > 0, got 0"):
        _write_gif(tmp_path / "v.gif", _video(), fps=0)
    assert not (tmp_path / "v.gif").exists()
