"""VideoPredictionModule: losses, scheduled sampling, metrics vs copy-last, checkpoints, loggers."""

from __future__ import annotations

import csv
import math

import lightning as L
import pytest
import torch
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger, WandbLogger

from tests.sna_synthetic_data import SyntheticPushDataModule
from vf_lightning.logging.video import PredictionVideoLogger, designated_pixel_maps, prediction_grid
from vf_lightning.models.pixels import points_to_distributions
from vf_lightning.models.sna import SNAPredictor
from vf_lightning.models.video_prediction import (
    SequenceImageMetrics,
    VideoPredictionModule,
    ground_truth_probability,
    load_predictor,
)

torch.set_num_threads(1)


def make_module(**kw) -> VideoPredictionModule:
    torch.manual_seed(0)
    return VideoPredictionModule(SNAPredictor(action_dim=4, ngf=4), **kw)


def trainer(tmp_path, logger, callbacks=(), max_steps=2) -> L.Trainer:
    return L.Trainer(
        max_steps=max_steps,
        logger=logger,
        callbacks=list(callbacks),
        default_root_dir=tmp_path,
        enable_progress_bar=False,
        enable_model_summary=False,
        enable_checkpointing=False,
        limit_val_batches=1,
        num_sanity_val_steps=0,
        log_every_n_steps=1,
        accelerator="cpu",
    )


def test_ground_truth_probability_inverse_sigmoid():
    assert ground_truth_probability(0, 900) == pytest.approx(900 / 901)
    half = 900 * math.log(900)
    assert ground_truth_probability(int(half), 900) == pytest.approx(0.5, abs=1e-3)
    assert ground_truth_probability(10**9, 900) == 0.0
    assert ground_truth_probability(0, 0) == 0.0
    # a floor keeps some teacher forcing for the whole run, and leaves the early schedule alone
    assert ground_truth_probability(10**9, 900, floor=0.25) == 0.25
    assert ground_truth_probability(0, 0, floor=0.25) == 0.25
    assert ground_truth_probability(0, 900, floor=0.25) == pytest.approx(900 / 901)
    with pytest.raises(ValueError, match="schedule_sampling_floor must be in \\[0, 1\\); got 1.0"):
        ground_truth_probability(0, 900, floor=1.0)
    with pytest.raises(ValueError, match="0.5"):
        ground_truth_probability(0, 0.5)


def test_sequence_metrics_psnr_and_ssim():
    metric = SequenceImageMetrics()
    target = torch.rand(2, 3, 1, 3, 16, 16)
    pred = target.clone()
    pred[:, 1] = (pred[:, 1] + 0.1).clamp(0, 1)
    pred[:, 2] = 0.5
    metric.update(pred, target)
    out = metric.compute()
    assert out["psnr"].shape == (3,) and out["ssim"].shape == (3,)
    assert out["psnr"][0] == pytest.approx(100.0)  # exact: capped by the 1e-10 MSE floor
    mse = (pred[:, 2].clamp(0, 1) - target[:, 2]).pow(2).mean()
    assert out["psnr"][2] == pytest.approx(float(-10 * torch.log10(mse)), rel=1e-4)
    assert out["ssim"][0] == pytest.approx(1.0, abs=1e-4) and out["ssim"][2] < out["ssim"][1] < 1
    with pytest.raises(ValueError, match=r"\(2, 3, 1, 3, 16, 16\)"):
        metric.update(pred, target[:, :2])


def test_sequence_metrics_are_fp32_inside_bf16_autocast():
    """bf16-mixed validation runs the metric under autocast: SSIM must still be computed in
    fp32 (its variances of near-flat tabletop frames cancel to noise in bf16; before the fix
    real play frames scored -0.94 instead of 0.94)."""
    torch.manual_seed(0)
    target = torch.full((2, 3, 2, 3, 48, 64), 0.6)
    target[..., 10:20, 20:34] = torch.rand(2, 3, 2, 3, 10, 14)  # a block on a flat table
    pred = (target + 0.01 * torch.randn_like(target)).clamp(0, 1)
    reference = SequenceImageMetrics()
    reference.update(pred, target)
    expected = reference.compute()
    under = SequenceImageMetrics()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        under.update(pred, target)
    got = under.compute()
    torch.testing.assert_close(got["ssim"], expected["ssim"])
    torch.testing.assert_close(got["psnr"], expected["psnr"])
    assert (0 < got["ssim"]).all() and (got["ssim"] <= 1).all()


def test_training_step_losses_and_scheduled_sampling(tmp_path):
    module = make_module(schedule_sampling_k=10.0)
    dm = SyntheticPushDataModule()
    t = trainer(tmp_path, CSVLogger(tmp_path), max_steps=3)
    t.fit(module, dm)
    m = t.callback_metrics
    for key in (
        "train/loss",
        "train/recon",
        "train/tv",
        "val/psnr",
        "val/ssim",
        "val/psnr_copy_last",
        "val/psnr_gain_over_copy_last",
        "val_step/psnr_01",
        "val_step/ssim_copy_last_03",
    ):
        assert key in m, key
    assert float(m["train/ground_truth_probability"]) == pytest.approx(
        ground_truth_probability(2, 10.0)
    )
    assert float(m["val/psnr_gain_over_copy_last"]) == pytest.approx(
        float(m["val/psnr"]) - float(m["val/psnr_copy_last"]), abs=1e-4
    )


def test_bad_batches_name_the_problem():
    module = make_module()
    with pytest.raises(ValueError, match="A=2"):
        module._unpack({"images": torch.rand(1, 5, 1, 3, 32, 32), "actions": torch.rand(1, 4, 2)})
    with pytest.raises(ValueError, match="keys"):
        module._unpack({"frames": torch.rand(1)})
    with pytest.raises(ValueError, match="'l3'"):
        VideoPredictionModule(SNAPredictor(), loss="l3")
    with pytest.raises(ValueError, match=r"\(10, 5\)"):
        VideoPredictionModule(SNAPredictor(), lr_decay_steps=(10, 5))


def test_lr_decay_linear():
    module = make_module(lr=1e-3, lr_decay_steps=(2, 4), end_lr=1e-5)
    conf = module.configure_optimizers()
    opt, sched = conf["optimizer"], conf["lr_scheduler"]["scheduler"]
    lrs = []
    for _ in range(6):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[:3] == pytest.approx([1e-3, 1e-3, 1e-3])
    assert lrs[3] == pytest.approx((1e-3 + 1e-5) / 2)
    assert lrs[4:] == pytest.approx([1e-5, 1e-5])


def test_checkpoint_round_trip_and_comparison_model(tmp_path):
    module = make_module()
    dm = SyntheticPushDataModule()
    t = trainer(tmp_path, False)
    t.fit(module, dm)
    path = tmp_path / "sna.ckpt"
    t.save_checkpoint(path)
    hparams = torch.load(path, map_location="cpu", weights_only=True)["hyper_parameters"]
    assert hparams["net"]["class_path"] == "vf_lightning.models.sna.SNAPredictor"
    net = load_predictor(path)
    assert not net.training and all(not p.requires_grad for p in net.parameters())
    for a, b in zip(net.state_dict().values(), module.net.state_dict().values()):
        assert torch.equal(a, b)
    assert VideoPredictionModule.load_predictor(path).variant == "sna"
    with pytest.raises(FileNotFoundError, match="nope.ckpt"):
        load_predictor(tmp_path / "nope.ckpt")
    # a DNA model logs the SNA checkpoint alongside as the comparison
    torch.manual_seed(1)
    dna = VideoPredictionModule(
        SNAPredictor(action_dim=4, ngf=4, variant="dna"),
        comparison_checkpoint=str(path),
        comparison_name="sna",
    )
    t2 = trainer(tmp_path, False, max_steps=1)
    t2.validate(dna, dm)
    m = t2.callback_metrics
    assert "val/psnr_sna" in m and "val_step/psnr_sna_03" in m
    assert float(m["val/psnr_sna"]) != pytest.approx(float(m["val/psnr"]))


def test_designated_pixel_maps_and_grid():
    maps = designated_pixel_maps(torch.tensor([[[[1, 2], [3, 0]]]]), 4, 5)
    assert maps.shape == (1, 1, 2, 4, 5) and maps[0, 0, 0, 1, 2] == 1 and maps.sum() == 2
    with pytest.raises(ValueError, match="outside the 4x5"):
        designated_pixel_maps(torch.tensor([[[[4, 0]]]]), 4, 5)
    real = torch.rand(2, 3, 2, 3, 8, 8)
    video = prediction_grid(real, real, maps.new_ones(2, 3, 2, 2, 8, 8) / 64)
    assert video.shape == (3, 3, 16, 2 * 3 * 8) and video.dtype == torch.uint8
    assert torch.equal(video[:, :, :8, :8], (real[0, :, 0] * 255).round().to(torch.uint8))


@pytest.mark.parametrize("kind", ["tensorboard", "csv", "wandb", "none"])
def test_video_callback_with_every_logger(tmp_path, kind):
    logger = {
        "tensorboard": lambda: TensorBoardLogger(tmp_path),
        "csv": lambda: CSVLogger(tmp_path),
        "wandb": lambda: WandbLogger(save_dir=str(tmp_path), offline=True),
        "none": lambda: False,
    }[kind]()
    callback = PredictionVideoLogger(num_sequences=2)
    t = trainer(tmp_path, logger, [callback], max_steps=2)
    t.fit(make_module(), SyntheticPushDataModule(views=2))
    assert callback.last_gif is not None and callback.last_gif.is_file()
    if kind == "tensorboard":
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        events = EventAccumulator(str(logger.log_dir), size_guidance={"images": 0}).Reload()
        assert any(tag.startswith("val/predictions") for tag in events.Tags()["images"])
    if kind == "wandb":  # the GIF reached the run's media, not only the local file
        import wandb

        wandb.finish()
        assert list(tmp_path.rglob("media/videos/val/predictions_*.gif")), sorted(str(p) for p in tmp_path.rglob("*.gif"))


def test_video_callback_logs_every_nth_validation_and_the_final_model_and_keeps_its_count(tmp_path):
    callback = PredictionVideoLogger(every_n_epochs=2, num_sequences=1)
    t = L.Trainer(max_steps=4, val_check_interval=1, check_val_every_n_epoch=None, logger=CSVLogger(tmp_path),
                  callbacks=[callback], default_root_dir=tmp_path, enable_progress_bar=False, enable_model_summary=False,
                  enable_checkpointing=False, limit_val_batches=1, num_sanity_val_steps=0, accelerator="cpu")
    t.fit(make_module(), SyntheticPushDataModule(views=1))
    gifs = sorted(p.name for p in tmp_path.rglob("predictions_step*.gif"))
    # validations 1 and 3 by the schedule, and 4: the last one, at max_steps
    assert gifs == ["predictions_step0000001.gif", "predictions_step0000003.gif", "predictions_step0000004.gif"]
    restored = PredictionVideoLogger(every_n_epochs=2)
    restored.load_state_dict(callback.state_dict())
    assert restored._validations == 4


def test_track_errors_score_the_advected_pixels_against_the_objects():
    module = make_module()  # context_frames 2
    b, t, v, n, h, w = 2, 5, 1, 2, 32, 32
    pixels = torch.zeros(b, t, v, n, 2)
    pixels[..., 0] = 10.0
    pixels[..., 1] = 4.0 + 3.0 * torch.arange(t).view(1, t, 1, 1)  # every object moves 3 px per frame
    visible = torch.ones(b, t, v, n, dtype=torch.bool)
    exact = points_to_distributions(pixels[:, 1:], h, w)  # the frames 1 .. T-1 the net predicts
    error, static, loss = module._track_errors(exact, pixels, visible)
    assert float(error) < 1e-2
    assert float(static) == pytest.approx((3 + 6 + 9) / 3)  # frames 2, 3, 4 against frame 1
    assert float(loss) < 1e-4
    still = points_to_distributions(pixels[:, 1:2].expand(-1, t - 1, -1, -1, -1), h, w)
    error, _, loss = module._track_errors(still, pixels, visible)
    assert float(error) == pytest.approx(float(static), abs=1e-2)
    assert float(loss) == pytest.approx((9 + 36 + 81) / 3, rel=1e-3)  # squared, the default
    module.track_loss = "distance"
    assert float(module._track_errors(still, pixels, visible)[2]) == pytest.approx(6.0, abs=1e-2)
    # an object out of view at the end does not count, however wrong its pixel
    visible[:, -1, :, 1] = False
    wrong = exact.clone()
    wrong[:, -1, :, 1] = points_to_distributions(torch.tensor([30.0, 30.0]), h, w)
    error, _, _ = module._track_errors(wrong, pixels, visible)
    assert float(error) < 1e-2
    # an object that stays put is left out by default (track_moving_px 1), scored with 0
    visible[:] = True
    pixels[:, :, :, 1, 1] = 4.0
    still_object = exact.clone()
    still_object[:, :, :, 1] = points_to_distributions(torch.tensor([10.0, 24.0]), h, w)  # 20 px off
    error, _, _ = module._track_errors(still_object, pixels, visible)
    assert float(error) < 1e-2
    # ... unless track_still_weight puts it back in the loss (not in the reported error),
    # relative to the one moving object per sample: 0.25 * 20^2 per predicted frame
    module.track_loss = "squared"
    _, _, loss = module._track_errors(still_object, pixels, visible)
    assert float(loss) < 1e-3
    module.track_still_weight = 0.25
    error, _, loss = module._track_errors(still_object, pixels, visible)
    assert float(error) < 1e-2
    assert float(loss) == pytest.approx(0.25 * 400.0, rel=1e-3)
    module.track_still_weight = 0.0
    module.track_moving_px = 0.0
    error, _, _ = module._track_errors(still_object, pixels, visible)
    assert float(error) == pytest.approx(10.0, abs=1e-2)  # half the scored objects are 20 px off


def test_track_loss_trains_the_advected_pixel_onto_the_moving_object(tmp_path):
    """With track_weight > 0 the predicted flows learn to carry the object's pixel along."""
    dm = SyntheticPushDataModule(num_trajectories=8, batch_size=8, object_tracks=True)
    module = make_module(track_weight=0.1, schedule_sampling_k=0.0, tv_weight=0.0, lr=3e-3)
    t = trainer(tmp_path, CSVLogger(tmp_path, name="", version=""), max_steps=80)
    t.fit(module, dm)
    metrics = t.callback_metrics
    for key in ("train/track_px", "val/track_px", "val/track_static_px"):
        assert key in metrics, key
    rows = [r for r in csv.DictReader(open(tmp_path / "metrics.csv")) if r.get("train/track_px")]
    first = sum(float(r["train/track_px"]) for r in rows[:3]) / 3
    last = sum(float(r["train/track_px"]) for r in rows[-5:]) / 5
    assert last < 0.7 * first, (first, last)  # measured: 3.38 -> 1.55 px


def test_gripper_track_loss_trains_the_advected_fingertip_onto_the_gripper(tmp_path):
    """gripper_track_weight > 0 alone (no object tracks) carries the gripper's pixel along, and
    the gripper metrics are logged next to the object ones."""
    dm = SyntheticPushDataModule(num_trajectories=8, batch_size=8, gripper_track=True)
    module = make_module(gripper_track_weight=0.1, schedule_sampling_k=0.0, tv_weight=0.0, lr=3e-3)
    t = trainer(tmp_path, CSVLogger(tmp_path, name="", version=""), max_steps=80)
    t.fit(module, dm)
    metrics = t.callback_metrics
    for key in ("train/gripper_px", "val/gripper_px", "val/gripper_static_px"):
        assert key in metrics, key
    assert "train/track_px" not in metrics
    rows = [r for r in csv.DictReader(open(tmp_path / "metrics.csv")) if r.get("train/gripper_px")]
    first = sum(float(r["train/gripper_px"]) for r in rows[:3]) / 3
    last = sum(float(r["train/gripper_px"]) for r in rows[-5:]) / 5
    assert last < 0.7 * first, (first, last)


def test_gripper_and_object_tracks_share_one_unroll_and_add_their_weighted_losses():
    torch.manual_seed(0)
    module = make_module(track_weight=0.5, gripper_track_weight=2.0)
    dm = SyntheticPushDataModule(object_tracks=True, gripper_track=True)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    images, actions, states = module._unpack(batch)
    tracks = module._track_inputs(batch, images, required=True)
    gripper = module._gripper_inputs(batch, images, required=True)
    out, both = module._predict_and_score(images, actions, states, tracks, gripper=gripper)
    assert out.pixel_distributions.shape[3] == 2  # the object, then the fingertip
    _, objects_only = module._predict_and_score(images, actions, states, tracks)
    _, gripper_only = module._predict_and_score(images, actions, states, None, gripper=gripper)
    torch.testing.assert_close(both["track_px"], objects_only["track_px"])
    torch.testing.assert_close(both["gripper_px"], gripper_only["gripper_px"])
    # the synthetic gripper is the tracked object: the same pixel, the same errors
    torch.testing.assert_close(both["gripper_px"], both["track_px"])
    assert "state" not in both  # no use_state: the loss is the image terms and the two tracks
    expected = both["recon"] + module.tv_weight * both["tv"] + 0.5 * both["track"] + 2.0 * both["gripper_track"]
    torch.testing.assert_close(both["loss"], expected)


def test_gripper_track_loss_needs_gripper_pixels_in_the_batch():
    module = make_module(gripper_track_weight=0.1)
    batch = {"images": torch.rand(1, 5, 1, 3, 32, 32), "actions": torch.rand(1, 4, 4)}
    with pytest.raises(ValueError, match="gripper_track_weight=0.1 needs batches with 'gripper_pixels'.*gripper_track: true"):
        module._gripper_inputs(batch, batch["images"], required=True)
    assert module._gripper_inputs(batch, batch["images"], required=False) is None
    batch["gripper_pixels"], batch["gripper_visible"] = torch.zeros(1, 5, 1, 1, 2), torch.ones(1, 5, 1, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"gripper_visible must be \(1, 5, 1, 1\)"):
        module._gripper_inputs(batch, batch["images"], required=True)
    with pytest.raises(ValueError, match="gripper_track_weight=-1"):
        make_module(gripper_track_weight=-1.0)


def test_track_loss_needs_object_tracks_in_the_batch():
    module = make_module(track_weight=0.1)
    batch = {"images": torch.rand(1, 5, 1, 3, 32, 32), "actions": torch.rand(1, 4, 4)}
    with pytest.raises(ValueError, match="track_weight=0.1 needs batches with 'object_pixels'.*object_tracks: true"):
        module._track_inputs(batch, batch["images"], required=True)
    assert module._track_inputs(batch, batch["images"], required=False) is None
    batch["object_pixels"], batch["object_visible"] = torch.zeros(1, 4, 1, 2, 2), torch.ones(1, 4, 1, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"object_pixels must be \[B, T, V, N, 2\] = \[1, 5, 1, N, 2\]"):
        module._track_inputs(batch, batch["images"], required=True)
    with pytest.raises(ValueError, match="track_weight=-1.0"):
        make_module(track_weight=-1.0)
    with pytest.raises(ValueError, match="track_loss must be 'squared' or 'distance'; got 'l1'"):
        make_module(track_loss="l1")
    with pytest.raises(ValueError, match=r"track_moving_px must be >= 0 \(pixels\); got -1"):
        make_module(track_moving_px=-1)
    with pytest.raises(ValueError, match=r"track_still_weight must be >= 0; got -0.5"):
        make_module(track_still_weight=-0.5)


def _windows(b: int = 4, t: int = 5, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "images": torch.rand(b, t, 1, 3, 16, 16, generator=g),
        "actions": torch.randn(b, t - 1, 4, generator=g) * 0.1,
        "states": torch.rand(b, t, 5, generator=g),
    }


def _fit(tmp_path, module, max_steps, ckpt_path=None) -> L.Trainer:
    t = trainer(tmp_path, False, max_steps=max_steps)
    t.fit(module, SyntheticPushDataModule(), ckpt_path=ckpt_path)
    return t


def test_a_fine_tune_loads_and_resumes_where_its_init_checkpoint_is_gone(tmp_path):
    """init_checkpoint is a saved hyper-parameter and __init__ runs in load_from_checkpoint: a
    fine-tune's checkpoint must load, and `fit --ckpt_path` resume, once its parent is gone."""
    parent = tmp_path / "parent" / "last.ckpt"
    parent.parent.mkdir()
    torch.save({"state_dict": {f"net.{k}": v for k, v in make_module().net.state_dict().items()}}, parent)
    module = make_module(init_checkpoint=str(parent))
    t = _fit(tmp_path, module, max_steps=2)
    child = tmp_path / "fine_tune.ckpt"
    t.save_checkpoint(child)
    parent.unlink()
    loaded = VideoPredictionModule.load_from_checkpoint(child, map_location="cpu", weights_only=True)
    assert loaded.init_checkpoint == str(parent)
    for key, value in module.net.state_dict().items():
        assert torch.equal(loaded.net.state_dict()[key], value), key
    batch = _windows()
    with torch.no_grad():
        a = module.net.eval()(batch["images"], batch["actions"], batch["states"]).images
        b = loaded.net.eval()(batch["images"], batch["actions"], batch["states"]).images
    assert torch.equal(a, b)
    resumed = make_module(init_checkpoint=str(parent))
    t2 = _fit(tmp_path, resumed, max_steps=3, ckpt_path=child)
    assert t2.global_step == 3


def test_a_new_fit_with_a_missing_init_checkpoint_fails_before_training(tmp_path):
    missing = tmp_path / "gone" / "parent.ckpt"
    module = make_module(init_checkpoint=str(missing))  # constructing does not read it
    t = trainer(tmp_path, False, max_steps=2)
    with pytest.raises(FileNotFoundError, match=r"init_checkpoint '.*gone/parent\.ckpt' is not a file"):
        t.fit(module, SyntheticPushDataModule())
    assert t.global_step == 0


def test_a_missing_comparison_checkpoint_fails_in_setup(tmp_path):
    missing = str(tmp_path / "dna" / "last.ckpt")
    module = make_module(comparison_checkpoint=missing)
    t = trainer(tmp_path, False, max_steps=4)
    with pytest.raises(FileNotFoundError, match=r"comparison_checkpoint '.*dna/last\.ckpt' is not a file"):
        t.fit(module, SyntheticPushDataModule())
    assert t.global_step == 0  # not at the first validation, after an epoch of training
    with pytest.raises(FileNotFoundError, match=r"comparison_checkpoint '.*dna/last\.ckpt' is not a file"):
        trainer(tmp_path, False).validate(make_module(comparison_checkpoint=missing), SyntheticPushDataModule())


def test_learning_rates_are_checked_at_construction():
    with pytest.raises(ValueError, match="lr must be a finite number > 0; got lr=0.0"):
        make_module(lr=0.0, lr_decay_steps=(2, 4))
    with pytest.raises(ValueError, match=r"end_lr must be a finite number >= 0 .*got end_lr=-1e-05"):
        make_module(end_lr=-1e-5)
    make_module(lr=1e-3, end_lr=0.0, lr_decay_steps=(2, 4)).configure_optimizers()


def test_scheduled_sampling_feeds_round_b_p_real_frames_at_every_step(monkeypatch):
    """training_step gives exactly round(B p) sequences the real frame at each predicted step."""
    masks = []

    def capture(module):
        forward = module.net.forward

        def recording(*args, **kwargs):
            masks.append(kwargs["ground_truth_mask"])
            return forward(*args, **kwargs)

        monkeypatch.setattr(module.net, "forward", recording)
        return module

    batch = _windows(b=4, t=5)
    capture(make_module(schedule_sampling_k=0, schedule_sampling_floor=0.5)).training_step(batch, 0)
    half = masks.pop()
    assert half.shape == (4, 4) and half.dtype == torch.bool
    assert half.sum(0).tolist() == [2, 2, 2, 2]
    capture(make_module(schedule_sampling_k=0, schedule_sampling_floor=0.0)).training_step(batch, 0)
    assert not masks.pop().any()
    capture(make_module(schedule_sampling_k=900.0)).training_step(batch, 0)  # step 0: p = 900/901
    assert masks.pop().all()


def test_l2_reconstruction_loss_is_the_mean_squared_error():
    batch = _windows()
    module = make_module(loss="l2", tv_weight=0.0)
    with torch.no_grad():
        out, losses = module._predict_and_score(batch["images"], batch["actions"], batch["states"], None)
    expected = torch.nn.functional.mse_loss(out.images.float(), batch["images"][:, 1:])
    torch.testing.assert_close(losses["recon"], expected)
    torch.testing.assert_close(losses["loss"], expected)
    assert float(expected) != pytest.approx(float(torch.nn.functional.l1_loss(out.images, batch["images"][:, 1:])))


def test_default_losses_are_l1_reconstruction_plus_weighted_flow_total_variation():
    """Defaults: recon = mean |pred - target| over the predicted frames 1..T-1; tv = mean
    |vertical difference| + mean |horizontal difference| of every flow field; loss = recon +
    1e-3 * tv."""
    batch = _windows()
    module = make_module()
    assert module.loss_name == "l1" and module.tv_weight == 1e-3
    with torch.no_grad():
        out, losses = module._predict_and_score(batch["images"], batch["actions"], batch["states"], None)
    target = batch["images"][:, 1:]
    expected_recon = (out.images.float() - target).abs().mean()
    torch.testing.assert_close(losses["recon"], expected_recon)
    assert float(expected_recon) != pytest.approx(float(torch.nn.functional.mse_loss(out.images, target)))
    flows = out.flows.float()  # [B, N, V, F, 2, H, W]
    assert flows.shape[:2] == (4, 4) and flows.shape[-3:] == (2, 16, 16)
    vertical = flows.diff(dim=-2).abs().mean()
    horizontal = flows.diff(dim=-1).abs().mean()
    assert vertical > 0 and horizontal > 0 and not torch.isclose(vertical, horizontal)
    torch.testing.assert_close(losses["tv"], vertical + horizontal)
    torch.testing.assert_close(losses["loss"], expected_recon + 1e-3 * (vertical + horizontal))


def test_state_loss_is_logged_and_weighted_into_the_total():
    batch = _windows()
    torch.manual_seed(0)
    module = VideoPredictionModule(
        SNAPredictor(action_dim=4, ngf=4, state_dim=5, use_state=True), tv_weight=0.0, state_weight=0.5
    )
    with torch.no_grad():
        out, losses = module._predict_and_score(batch["images"], batch["actions"], batch["states"], None)
    assert out.states.shape == (4, 4, 5)
    state = torch.nn.functional.mse_loss(out.states, batch["states"][:, 1:])
    torch.testing.assert_close(losses["state"], state)
    torch.testing.assert_close(losses["loss"], losses["recon"] + 0.5 * state)
    # states for the context frames only would broadcast [B, 1, S] against [B, T-1, S]
    with pytest.raises(ValueError, match=r"T=5 frames .*got states \(4, 2, 5\).*\(4, 1, 5\).*\(4, 4, 5\)"):
        module._predict_and_score(batch["images"], batch["actions"], batch["states"][:, :2], None)
