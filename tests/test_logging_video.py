"""GIF writing of :mod:`vf_lightning.logging.video` (the evaluate rollouts and the training videos)."""

from __future__ import annotations

import pytest
import torch

from vf_lightning.logging.video import _write_gif, read_gif, send_video, tensorboard_video_supported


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


def test_moviepy_2_without_editor_falls_back_to_a_film_strip_not_an_empty_video(tmp_path, monkeypatch):
    """moviepy 2 has no ``moviepy.editor``; TensorBoard's ``add_video`` then writes an event
    with no image. Where that import fails the video goes to TensorBoard as a film strip."""
    import sys

    from lightning.pytorch.loggers import TensorBoardLogger
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    fake = tmp_path / "site" / "moviepy"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("__version__ = '2.0.0'\n")  # moviepy 2: no editor module
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    for name in [m for m in sys.modules if m == "moviepy" or m.startswith("moviepy.")]:
        monkeypatch.delitem(sys.modules, name)
    assert not tensorboard_video_supported()
    logger = TensorBoardLogger(save_dir=str(tmp_path / "tb"), name="run")
    send_video([logger], "val/predictions", _video(), step=7, fps=4)
    logger.experiment.flush()
    events = EventAccumulator(logger.log_dir, size_guidance={"images": 0}).Reload()
    assert events.Tags()["images"] == ["val/predictions_filmstrip"]
    (image,) = events.Images("val/predictions_filmstrip")
    assert image.step == 7 and len(image.encoded_image_string) > 0
    assert (image.width, image.height) == (30, 8)  # three 10-px frames side by side
