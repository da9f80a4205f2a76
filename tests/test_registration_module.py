"""Registration LightningModule: curriculum on h, pair sampling, training loop, checkpoints, panels."""

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from lightning.pytorch.loggers import Logger
from torch.utils.data import DataLoader, Dataset

from vf_lightning.models.registration import RegistrationNetwork, UnFlowLoss
from vf_lightning.models.registration_module import (
    RegistrationModule,
    curriculum_gap,
    flow_to_rgb,
    load_registration_network,
    rotate_about_centres,
)

SMALL = {"down_channels": (4, 8, 8), "up_channels": (8, 4, 4)}


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# ------------------------------------------------------------------------------------ curriculum
def test_curriculum_exact_at_endpoints():
    total = 60_000
    assert curriculum_gap(0, total) == 1.0
    assert curriculum_gap(20_000, total) == 8.0  # 1 -> 8 over the first third (20k of 60k)
    assert curriculum_gap(60_000, total) == 8.0
    assert curriculum_gap(10_000, total) == pytest.approx(4.5)
    assert curriculum_gap(19_999, total) < 8.0
    assert curriculum_gap(0, 90, h_min=2, h_max=5, fraction=0.5) == 2.0
    assert curriculum_gap(45, 90, h_min=2, h_max=5, fraction=0.5) == 5.0
    assert curriculum_gap(0, 10, fraction=0.0) == 8.0
    values = [curriculum_gap(s, 300) for s in range(301)]
    assert all(b >= a for a, b in zip(values, values[1:]))


def test_curriculum_bad_args_name_value():
    with pytest.raises(ValueError, match="fraction.*1.5"):
        curriculum_gap(0, 10, fraction=1.5)
    with pytest.raises(ValueError, match="h_min=9"):
        curriculum_gap(0, 10, h_min=9, h_max=8)
    with pytest.raises(ValueError, match="step=-1"):
        curriculum_gap(-1, 10)


# ------------------------------------------------------------------------------------ data
class MovingSquares(Dataset):
    """Windows ``[T, V, 3, H, W]`` of a square moving one pixel per frame on a textured table."""

    def __init__(self, n: int = 4, frames: int = 9, size: int = 32, views: int = 2) -> None:
        self.n, self.frames, self.size, self.views = n, frames, size, views

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        g = torch.Generator().manual_seed(i)
        s = self.size
        table = 0.4 + 0.1 * torch.rand(3, 1, 1, generator=g)
        out = torch.empty(self.frames, self.views, 3, s, s)
        r0, c0 = 8 + i % 4, 6
        for t in range(self.frames):
            for v in range(self.views):
                img = table.expand(3, s, s).clone()
                img[:, r0 : r0 + 8, c0 + t + v : c0 + t + v + 8] = torch.tensor([0.9, 0.2, 0.1]).view(3, 1, 1)
                out[t, v] = img
        return {"images": out, "actions": torch.zeros(self.frames - 1, 2), "states": torch.zeros(self.frames, 5)}


class ImageLogger(Logger):
    """Collects what the module sends to an image-capable logger."""

    def __init__(self):
        super().__init__()
        self.images: list[tuple[str, np.ndarray, int]] = []
        self.metrics: list[dict] = []

    @property
    def name(self):
        return "capture"

    @property
    def version(self):
        return 0

    def log_hyperparams(self, params, *args, **kwargs):
        pass

    def log_metrics(self, metrics, step=None):
        self.metrics.append(dict(metrics, step=step))

    def log_image(self, key, images, step=None):
        self.images += [(key, img, step) for img in images]


def small_trainer(root, logger, max_steps: int) -> pl.Trainer:
    """A CPU trainer that logs every step and validates one batch, without progress output."""
    return pl.Trainer(
        max_steps=max_steps,
        logger=logger,
        log_every_n_steps=1,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=root,
        num_sanity_val_steps=0,
        limit_val_batches=1,
        accelerator="cpu",
    )


def test_training_logs_curriculum_panels_and_checkpoint_roundtrip(tmp_path):
    torch.manual_seed(0)
    module = RegistrationModule(
        network=RegistrationNetwork(**SMALL),
        loss=UnFlowLoss(occlusion_masking=True),
        h_max=8,
        curriculum_fraction=0.5,
        panel_every_n_steps=2,
        panel_examples=2,
    )
    logger = ImageLogger()
    trainer = small_trainer(tmp_path, logger, max_steps=4)
    loader = DataLoader(MovingSquares(), batch_size=2)
    trainer.fit(module, loader, loader)
    hs = [m["curriculum/h"] for m in logger.metrics if "curriculum/h" in m]
    # 4 steps, ramp over the first 2: h = 1, 4.5, 8, 8
    assert hs == pytest.approx([1.0, 4.5, 8.0, 8.0])
    assert any("val/loss" in m for m in logger.metrics) and any("val/loss_h8" in m for m in logger.metrics)
    keys = {k for k, _, _ in logger.images}
    assert "train/panel" in keys and "val/panel_h8" in keys
    panel = next(img for k, img, _ in logger.images if k == "train/panel")
    assert panel.dtype == np.uint8 and panel.shape == (2 * 32, 5 * 32, 3)
    ckpt = tmp_path / "reg.ckpt"
    trainer.save_checkpoint(ckpt)
    net = load_registration_network(ckpt)
    assert net.config == module.network.config
    x, y = torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32)
    assert torch.allclose(net.register(x, y), module.register(x, y))


def test_correlation_head_trains_logs_match_and_roundtrips(tmp_path):
    torch.manual_seed(0)
    network = RegistrationNetwork(**SMALL, head="correlation", max_displacement=4, feature_channels=4)
    module = RegistrationModule(
        network=network, loss=UnFlowLoss(match_weight=1.0, change_weight=5.0, match_pixels=32), h_max=8
    )
    logger = ImageLogger()
    trainer = small_trainer(tmp_path, logger, max_steps=3)
    before = [p.detach().clone() for p in network.parameters()]
    loader = DataLoader(MovingSquares(), batch_size=2)
    trainer.fit(module, loader, loader)
    matches = [m["train/match"] for m in logger.metrics if "train/match" in m]
    assert len(matches) == 3 and all(m > 0 for m in matches)
    assert any("train/correlation_scale" in m for m in logger.metrics)
    assert any(not torch.equal(a, b) for a, b in zip(before, network.parameters()))
    ckpt = tmp_path / "corr.ckpt"
    trainer.save_checkpoint(ckpt)
    net = load_registration_network(ckpt)
    assert net.head == "correlation" and net.config == network.config
    x, y = torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32)
    assert torch.allclose(net.register(x, y), module.register(x, y))


def test_load_from_checkpoint_rebuilds_a_non_default_network_and_loss(tmp_path):
    """The network and loss configs are in the hyper-parameters: load_from_checkpoint rebuilds
    them (it built the default network, whose weights do not fit, and the default loss), for a
    plain Trainer's checkpoint and for LightningCLI's (``_class_path``); a checkpoint without
    them (written before) still loads through load_registration_network."""
    torch.manual_seed(0)
    network = RegistrationNetwork(**SMALL, head="correlation", max_displacement=4, feature_channels=4)
    loss = UnFlowLoss(census_radius=2, scales=[1.0, 0.5], change_weight=5.0, match_weight=1.0, match_pixels=32)
    module = RegistrationModule(network=network, loss=loss, h_max=2, panel_every_n_steps=0)
    trainer = small_trainer(tmp_path, False, max_steps=1)
    loader = DataLoader(MovingSquares(frames=3), batch_size=2)
    trainer.fit(module, loader, loader)
    ckpt = tmp_path / "reg.ckpt"
    trainer.save_checkpoint(ckpt)
    blob = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert blob["hyper_parameters"]["network"] == {
        "class_path": "vf_lightning.models.registration.RegistrationNetwork", "init_args": network.config
    }
    assert blob["hyper_parameters"]["loss"]["init_args"] == loss.config
    cli_ckpt = tmp_path / "cli.ckpt"  # as `python -m vf_lightning fit` writes it
    blob["hyper_parameters"]["_class_path"] = "vf_lightning.models.registration_module.RegistrationModule"
    torch.save(blob, cli_ckpt)
    x, y = torch.rand(2, 3, 32, 32), torch.rand(2, 3, 32, 32)
    module.eval()
    torch.manual_seed(1)
    expected = module._pair_loss(x, y)[0]["loss"]
    for path in (ckpt, cli_ckpt):
        loaded = RegistrationModule.load_from_checkpoint(path, map_location="cpu", weights_only=True).eval()
        assert loaded.network.config == network.config and loaded.loss.config == loss.config
        assert loaded.h_max == 2
        for key, value in module.state_dict().items():
            assert torch.equal(loaded.state_dict()[key], value), key
        assert torch.equal(loaded.register(x, y), module.register(x, y))
        torch.manual_seed(1)  # the matching term draws its pixels
        assert torch.equal(loaded._pair_loss(x, y)[0]["loss"], expected)
    old = tmp_path / "old.ckpt"
    for key in ("network", "loss"):
        del blob["hyper_parameters"][key]
    torch.save(blob, old)
    net = load_registration_network(old)
    assert net.config == network.config and torch.equal(net.register(x, y), module.register(x, y))


def test_match_weight_needs_the_correlation_head():
    with pytest.raises(ValueError, match="match_weight=1.0 needs network.head='correlation'.*'flow'"):
        RegistrationModule(network=RegistrationNetwork(**SMALL), loss=UnFlowLoss(match_weight=1.0))


def test_pair_sampling_respects_gap_and_window():
    module = RegistrationModule(network=RegistrationNetwork(**SMALL), gap_sampling="fixed")
    t = torch.arange(9.0).view(1, 9, 1, 1, 1, 1).expand(64, 9, 2, 3, 4, 4)  # frame index as pixel value
    first, second, gaps = module._sample_pairs(t, 5)
    assert (gaps == 5).all()
    assert torch.equal(second - first, torch.full_like(first, 5.0))
    assert first.max() <= 3 and first.min() >= 0
    module.gap_sampling = "uniform"
    first, second, gaps = module._sample_pairs(t, 8)
    assert gaps.min() >= 1 and gaps.max() <= 8 and len(set(gaps.tolist())) > 3
    assert torch.equal((second - first)[:, 0, 0, 0], gaps.repeat_interleave(2).float())
    with pytest.raises(ValueError, match="9 frames.*gap 9"):
        module._sample_pairs(t, 9)


def test_rotate_about_centres_turns_counter_clockwise_on_screen():
    img = torch.zeros(2, 1, 5, 7)
    img[:, 0, 2, 4] = 1.0  # two pixels right of the centre (2, 2)
    centres = torch.tensor([[2.0, 2.0], [2.0, 2.0]])
    assert torch.allclose(rotate_about_centres(img, torch.zeros(2), centres), img)
    turned = rotate_about_centres(img, torch.tensor([90.0, -90.0]), centres)[:, 0]
    assert torch.nonzero(turned[0] > 0.5).tolist() == [[0, 2]]  # up: counter-clockwise with rows pointing down
    assert torch.nonzero(turned[1] > 0.5).tolist() == [[4, 2]]
    assert float(turned[0].sum()) == pytest.approx(1.0, abs=1e-5)
    with pytest.raises(ValueError, match=r"degrees \[N\].*\(2, 1, 5, 7\), \(3,\)"):
        rotate_about_centres(img, torch.zeros(3), centres)


def test_turned_pairs_turn_the_chosen_share_of_second_frames(tmp_path):
    torch.manual_seed(0)
    module = RegistrationModule(network=RegistrationNetwork(**SMALL), rotation_deg=30.0, rotation_probability=0.5)
    second = torch.rand(400, 3, 8, 8)
    out, degrees = module._turn_pairs(second)
    turned = degrees != 0
    assert 0.4 < float(turned.float().mean()) < 0.6 and float(degrees.abs().max()) <= 30.0 and float(degrees.abs().max()) > 25.0
    assert torch.equal(out[~turned], second[~turned])  # the others as they were
    assert all(not torch.allclose(a, b) for a, b in zip(out[turned], second[turned]))
    module.rotation_probability = 0.0
    assert torch.equal(module._turn_pairs(second)[0], second)
    # training turns pairs and says how many; validation never does
    module = RegistrationModule(network=RegistrationNetwork(**SMALL), h_max=2, rotation_deg=45.0, rotation_probability=1.0)
    logger = ImageLogger()
    trainer = small_trainer(tmp_path, logger, max_steps=2)
    loader = DataLoader(MovingSquares(), batch_size=2)
    trainer.fit(module, loader, loader)
    assert [m["train/turned_share"] for m in logger.metrics if "train/turned_share" in m] == [1.0, 1.0]


def test_module_bad_args_name_value():
    with pytest.raises(ValueError, match="gap_sampling.*'random'"):
        RegistrationModule(network=RegistrationNetwork(**SMALL), gap_sampling="random")
    with pytest.raises(ValueError, match="curriculum_fraction.*2"):
        RegistrationModule(network=RegistrationNetwork(**SMALL), curriculum_fraction=2.0)
    with pytest.raises(ValueError, match=r"\[B, T, V, C, H, W\]"):
        RegistrationModule._images({"images": torch.rand(2, 3, 8, 8)})
    for kwargs, message in (({"rotation_deg": -5.0}, r"rotation_deg must be a number in \[0, 180\], got -5.0"),
                            ({"rotation_deg": 30.0, "rotation_probability": 1.5}, r"rotation_probability must be .*\[0, 1\], got 1.5"),
                            ({"rotation_deg": float("nan")}, "rotation_deg .* got nan"),
                            ({"rotation_probability": 0.5}, "rotation_probability=0.5 turns pairs by at most rotation_deg=0")):
        with pytest.raises(ValueError, match=message):
            RegistrationModule(network=RegistrationNetwork(**SMALL), **kwargs)


def test_flow_to_rgb():
    flow = torch.zeros(1, 2, 4, 4)
    flow[0, 1, :, 2:] = 3.0  # rightwards on the right half
    rgb = flow_to_rgb(flow)
    assert rgb.shape == (1, 3, 4, 4)
    assert rgb[..., :2].abs().max() == 0  # no motion is black
    assert rgb[..., 2:].max() == pytest.approx(1.0)
