"""Relative-arrangement tasks rendered in the tabletop env: labels, storage, meta-batches."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest
import torch
from gl_helpers import NO_GL as _NO_GL
from gl_helpers import needs_gl

from vf_lightning.data.relative import (
    DIRECTIONS,
    RelativeSpec,
    RelativeTaskDataset,
    RelativeTasksDataModule,
    direction_of,
    generate_relative_dataset,
    load_relative_dataset,
)

pytestmark = pytest.mark.render

SPEC = RelativeSpec(num_pairs=2, images_per_direction=4, image_height=32, image_width=32, seed=3)




@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    if _NO_GL is not None:
        pytest.skip(_NO_GL)
    path = tmp_path_factory.mktemp("relative") / "train.h5"
    generate_relative_dataset(path, SPEC, progress=False)
    return path


def test_direction_of_compass():
    offsets = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1.0]])
    assert direction_of(offsets).tolist() == list(range(8))
    assert DIRECTIONS[direction_of(np.array([0.1, -0.01]))] == "E"


def test_generated_labels_match_the_simulated_poses(rendered):
    data = load_relative_dataset(rendered, SPEC)
    n = SPEC.num_pairs * 8 * SPEC.images_per_direction
    assert data.images.shape == (n, 1, 32, 32, 3) and data.images.dtype == np.uint8
    with h5py.File(rendered) as f:
        xy = f["object_xy"][()]
        dis = f["distractor_xy"][()]
        gripper = f["gripper"][()]
        pixels = f["object_pixels"][()]
        assert json.loads(f.attrs["spec"]) == SPEC.as_json()
    assert (direction_of(xy[:, 0] - xy[:, 1]) == data.direction).all()
    assert np.bincount(data.direction, minlength=8).tolist() == [n // 8] * 8
    dist = np.linalg.norm(xy[:, 0] - xy[:, 1], axis=-1)
    assert (dist >= SPEC.distance_range[0] - 1e-6).all() and (dist <= SPEC.distance_range[1] + 1e-6).all()
    # distractors: present in some images, absent (NaN) otherwise, counts consistent
    present = ~np.isnan(dis[..., 0])
    assert (present.sum(1) == data.num_distractors).all()
    assert 0.1 < (data.num_distractors > 0).mean() < 0.6
    # the arm moves around: it is not a cue for the task
    assert gripper[:, :2].std(0).min() > 0.05
    # both blocks inside the frame of the classifier's camera
    assert (pixels[:, :, 0, 0] > -0.5).all() and (pixels[:, :, 0, 0] < 31.5).all()
    # different pairs have different block colours, and images differ
    per_pair = [data.images[data.pair == p].mean() for p in range(SPEC.num_pairs)]
    assert per_pair[0] != per_pair[1]
    assert len({data.images[i].tobytes() for i in range(n)}) == n


def test_generation_is_deterministic(rendered, tmp_path):
    again = generate_relative_dataset(tmp_path / "again.h5", SPEC, progress=False)
    a, b = load_relative_dataset(rendered), load_relative_dataset(again)
    assert np.array_equal(a.images, b.images) and np.array_equal(a.direction, b.direction)


def test_spec_mismatch_and_corrupt_files_are_refused(rendered, tmp_path):
    from dataclasses import replace

    with pytest.raises(ValueError, match="num_pairs: stored=2 wanted=3"):
        load_relative_dataset(rendered, replace(SPEC, num_pairs=3))
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    with pytest.raises(ValueError, match="bad.h5 is not a readable HDF5 file"):
        load_relative_dataset(bad)
    with pytest.raises(FileNotFoundError, match="nope.h5"):
        load_relative_dataset(tmp_path / "nope.h5")


def test_task_items_are_positives_and_same_pair_negatives(rendered):
    data = load_relative_dataset(rendered)
    ds = RelativeTaskDataset(data, view="front", support_size=2, query_positives=2, query_negatives=3, random=False)
    assert len(ds) == SPEC.num_pairs * 8
    lookup = {data.images[i, 0].tobytes(): i for i in range(len(data.pair))}
    for i in (0, 5, 11):
        item = ds[i]
        assert item["support"].shape == (2, 3, 32, 32) and item["query"].shape == (5, 3, 32, 32)
        assert item["query_labels"].tolist() == [1, 1, 0, 0, 0]
        p, d = int(item["pair"]), int(item["direction"])

        def index(img: torch.Tensor) -> int:
            return lookup[(img.permute(1, 2, 0) * 255).round().to(torch.uint8).numpy().tobytes()]

        support_idx = [index(x) for x in item["support"]]
        query_idx = [index(x) for x in item["query"]]
        assert all(data.pair[j] == p for j in support_idx + query_idx)
        assert all(data.direction[j] == d for j in support_idx + query_idx[:2])
        assert all(data.direction[j] != d for j in query_idx[2:])
        assert not set(support_idx) & set(query_idx)
        # fixed draws in validation mode
        assert torch.equal(ds[i]["support"], item["support"])
    with pytest.raises(ValueError, match="fewer than support_size \\+ query_positives = 5"):
        RelativeTaskDataset(data, support_size=3, query_positives=2)
    with pytest.raises(ValueError, match="view='side' is not a stored camera"):
        RelativeTaskDataset(data, view="side")


@needs_gl
def test_datamodule_generates_once_and_batches_tasks(tmp_path):
    kw = dict(
        data_dir=str(tmp_path / "rel"), train_pairs=1, val_pairs=1, images_per_direction=3,
        image_height=24, image_width=24, meta_batch_size=4, support_size=2, query_positives=1,
        query_negatives=2, tasks_per_epoch=8,
    )
    dm = RelativeTasksDataModule(**kw)
    dm.prepare_data()
    mtimes = {s: os.path.getmtime(dm.path(s)) for s in ("train", "val")}
    RelativeTasksDataModule(**kw).prepare_data()  # reuses the files
    assert {s: os.path.getmtime(dm.path(s)) for s in ("train", "val")} == mtimes
    with h5py.File(dm.path("val")) as f:
        assert json.loads(f.attrs["spec"])["object_split"] == "heldout"
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["support"].shape == (4, 2, 3, 24, 24)
    assert batch["query"].shape == (4, 3, 3, 24, 24)
    assert batch["query_labels"].shape == (4, 3)
    assert len(dm.val_set) == 8
    with pytest.raises(ValueError, match="images_per_direction: stored=3 wanted=4"):
        RelativeTasksDataModule(**{**kw, "images_per_direction": 4}).prepare_data()
    with pytest.raises(ValueError, match="view='top' must be one of cameras"):
        RelativeTasksDataModule(**{**kw, "view": "top"})
    with pytest.raises(ValueError, match="images_per_direction=2 must be >= support_size"):
        RelativeTasksDataModule(**{**kw, "images_per_direction": 2})


def test_far_images_are_negatives_of_every_task_of_their_pair(rendered, tmp_path):
    from dataclasses import replace

    spec = replace(SPEC, num_pairs=1, far_per_pair=6)
    path = generate_relative_dataset(tmp_path / "far.h5", spec, progress=False)
    data = load_relative_dataset(path, spec)
    far = np.flatnonzero(data.direction == -1)
    assert len(far) == 6 and len(data.direction) == 8 * SPEC.images_per_direction + 6
    with h5py.File(path) as f:
        xy = f["object_xy"][()]
    dist = np.linalg.norm(xy[:, 0] - xy[:, 1], axis=-1)
    assert (dist[far] >= 0.25 - 1e-6).all() and (dist[far] <= 0.45 + 1e-6).all()
    # the direction images are those a file without far images holds (far ones come after)
    plain = load_relative_dataset(generate_relative_dataset(tmp_path / "plain.h5", replace(spec, far_per_pair=0), progress=False))
    assert np.array_equal(plain.images, data.images[: len(plain.images)])
    ds = RelativeTaskDataset(data, support_size=2, query_positives=2, query_negatives=3, random=False)
    for key, neg in ds.negatives.items():
        assert set(far) <= set(neg.tolist()) and not set(far) & set(ds.positives[key].tolist())
    with pytest.raises(ValueError, match="far_distance_range must satisfy distance_range max"):
        replace(SPEC, far_per_pair=2, far_distance_range=(0.15, 0.3)).validate()


def test_a_file_written_before_far_images_existed_still_loads(rendered, tmp_path):
    old = tmp_path / "old.h5"
    old.write_bytes(rendered.read_bytes())
    with h5py.File(old, "a") as f:
        spec = json.loads(f.attrs["spec"])
        del spec["far_per_pair"], spec["far_distance_range"]
        f.attrs["spec"] = json.dumps(spec)
    assert load_relative_dataset(old, SPEC).images.shape[0] == SPEC.num_pairs * 8 * SPEC.images_per_direction


def test_a_file_whose_spec_lacks_object_scale_is_refused_naming_it(rendered, tmp_path):
    """Files rendered before object_scale / object_two_tone / min_gap were recorded read as the
    scene of then (1.0, flat colours, no footprint check) and are refused against today's spec."""
    old = tmp_path / "old.h5"
    old.write_bytes(rendered.read_bytes())
    with h5py.File(old, "a") as f:
        spec = json.loads(f.attrs["spec"])
        del spec["object_scale"], spec["object_two_tone"], spec["min_gap"]
        f.attrs["spec"] = json.dumps(spec)
    with pytest.raises(ValueError, match=r"min_gap: stored=0.0 wanted=0.01; object_scale: stored=1.0 wanted=1.5; object_two_tone: stored=False wanted=True"):
        load_relative_dataset(old, SPEC)
    assert SPEC.object_scale == 1.5 and SPEC.object_two_tone is True  # the env's defaults
    with pytest.raises(ValueError, match=r"object_scale must be in \[0.25, 3.0\], got 5.0"):
        RelativeSpec(object_scale=5.0).validate()


def test_the_rendering_env_has_the_specs_block_scale_and_colours():
    from dataclasses import replace

    from vf_lightning.data.relative import _env_for

    env = _env_for(replace(SPEC, object_scale=1.0, object_two_tone=False))
    try:
        assert env.config.object_scale == 1.0 and env.config.object_two_tone is False
    finally:
        env.close()
    dm = RelativeTasksDataModule(data_dir="unused", object_scale=2.0, object_two_tone=False)
    assert dm.specs["train"].object_scale == 2.0 and dm.specs["val"].object_two_tone is False


def test_rendered_pairs_never_intersect(rendered):
    from vf_lightning.data.relative import _env_for
    from vf_lightning.envs.objects import lblock_footprint_gap

    with h5py.File(rendered) as f:
        xy, yaw, pair = f["object_xy"][()], f["object_yaw"][()], f["pair"][()]
    env = _env_for(SPEC)
    try:
        for p in range(SPEC.num_pairs):
            env.reset(seed=SPEC.seed * 100_003 + p)  # the pair's blocks
            a, b = env.task.scene.blocks
            for i in np.flatnonzero(pair == p):
                assert lblock_footprint_gap(a, xy[i, 0], float(yaw[i, 0]), b, xy[i, 1], float(yaw[i, 1])) >= SPEC.min_gap - 1e-6
    finally:
        env.close()


def test_scene_settings_change_the_images_and_are_recorded(rendered, tmp_path):
    """``scene`` renders the images in the suite's lights and camera placements. The spec records
    it, so a file of another scene is refused naming it, and a spec at the defaults names no
    scene, as files rendered before the setting existed (``rendered``'s)."""
    from dataclasses import replace

    base = replace(SPEC, num_pairs=1, images_per_direction=1, far_per_pair=0)
    dark = replace(base, scene={"headlight_ambient": 0.1, "headlight_diffuse": 0.15, "light_diffuse": 0.1})
    moved = {"front": {"position": [0.1, -0.45, 0.5], "target": [0.0, 0.05, 0.0], "fovy": 45}}
    turned = replace(base, scene={"camera_placements": moved, "headlight_diffuse": 0.5})  # 0.5: the default
    files = {name: generate_relative_dataset(tmp_path / f"{name}.h5", spec, progress=False)
             for name, spec in (("base", base), ("dark", dark), ("turned", turned))}
    images = {name: load_relative_dataset(path, spec).images.astype(np.float64)
              for (name, path), spec in zip(files.items(), (base, dark, turned))}
    assert images["base"].mean() - images["dark"].mean() >= 10  # grey levels, the same poses
    assert np.abs(images["base"] - images["turned"]).mean() >= 5
    with h5py.File(files["dark"]) as f:
        assert json.loads(f.attrs["spec"])["scene"] == {"headlight_ambient": 0.1, "headlight_diffuse": 0.15, "light_diffuse": 0.1}
    with h5py.File(files["turned"]) as f:  # the moved camera only; the default light is no setting
        assert json.loads(f.attrs["spec"])["scene"] == {
            "camera_placements": {"front": {"position": [0.1, -0.45, 0.5], "target": [0.0, 0.05, 0.0], "fovy": 45.0}}
        }
    with pytest.raises(ValueError, match=r"different settings \(scene: stored=\{'headlight_ambient': 0.1.*wanted=None\)"):
        load_relative_dataset(files["dark"], base)
    with h5py.File(rendered) as f:
        assert "scene" not in json.loads(f.attrs["spec"])
    assert "scene" not in replace(SPEC, scene={"light_diffuse": 0.35}).as_json()  # the default
    side = {"side": {"position": [0.6, 0.1, 0.3], "target": [0.0, 0.0, 0.0], "fovy": 40}}
    assert "scene" not in replace(SPEC, scene={"camera_placements": side}).as_json()  # not a camera it renders


def test_bad_scene_settings_are_refused_naming_them():
    with pytest.raises(ValueError, match=r"scene names \['table_friction'\]; a relative data set may set only"):
        RelativeTasksDataModule(data_dir="unused", scene={"table_friction": [0.6, 0.005, 0.0001]})
    with pytest.raises(ValueError, match=r"headlight_diffuse=-1 must be a grey level in \[0, 1\]"):
        RelativeTasksDataModule(data_dir="unused", scene={"headlight_diffuse": -1})
    with pytest.raises(ValueError, match=r"camera_placements names unknown cameras \['back'\]"):
        RelativeSpec(scene={"camera_placements": {"back": {"position": [0, 1, 1], "target": [0, 0, 0], "fovy": 40}}}).validate()
    with pytest.raises(ValueError, match=r"scene must map .* got \[1\]"):
        RelativeSpec(scene=[1]).validate()
