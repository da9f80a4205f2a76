"""``collect`` with the real MuJoCo tabletop at 32x32: CLI, workers, resume, bad input, auto-collect."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from vf_lightning.data import store
from vf_lightning.data.collect import (
    DEFAULT_SAMPLER,
    CollectionConfig,
    collect,
    main,
    trajectory_seeds,
)
from vf_lightning.data.datamodule import PlayDataModule
from vf_lightning.data.store import ManifestMismatchError
from vf_lightning.envs.config import TabletopConfig

ROOT = Path(__file__).resolve().parents[1]
SMALL_ENV = ["--env.image_height", "32", "--env.image_width", "32", "--env.num_objects", "2"]


def tiny_config(**overrides) -> CollectionConfig:
    env = TabletopConfig(image_height=32, image_width=32, num_objects=2, action_space="xyz_yaw_grasp")
    sampler = {"name": "grasp_reflex", "low": [-0.05, -0.05, -0.05, -0.39], "high": [0.05, 0.05, 0.05, 0.39], "z_threshold": 0.03}
    fields = {"env": env, "sampler": sampler, "num_trajectories": 4, "trajectory_length": 8, "trajectories_per_shard": 2, "workers": 1}
    fields.update(overrides)
    return CollectionConfig(**fields)


def run_cli(*args, cwd=ROOT):
    env = dict(os.environ, WANDB_MODE="disabled")
    return subprocess.run([sys.executable, "-m", "vf_lightning", "collect", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def read_all(directory):
    out = {}
    for path in store.list_shards(directory):
        with h5py.File(path, "r") as fh:
            for key in fh:
                out[key] = {name: fh[key][name][()] for name in ("images", "actions", "states")}
                out[key]["sampler_seed"] = int(fh[key].attrs["sampler_seed"])
    return out


def test_cli_config_file_progress_and_rerun(tmp_path):
    out = tmp_path / "push"
    args = ["--config", str(ROOT / "configs/collect/push.yaml"), *SMALL_ENV, "--num_trajectories", "4", "--trajectory_length", "6", "--trajectories_per_shard", "2", "--output_dir", str(out)]
    result = run_cli(*args)
    assert result.returncode == 0, result.stderr
    assert "4/4 trajectories in 2 shards (complete)" in result.stdout
    assert "traj" in result.stderr  # the tqdm progress bar
    manifest = json.loads((out / "manifest.json").read_text(), parse_constant=lambda c: pytest.fail(f"manifest is not strict JSON: {c}"))
    assert manifest["spec"]["env"]["time_limit"] == "inf"
    assert manifest["shapes"]["images"] == [6, 2, 32, 32, 3] and manifest["shapes"]["actions"] == [5, 2]
    assert manifest["spec"]["sampler"]["name"] == "gaussian" and manifest["camera_names"] == ["front", "side"]
    assert manifest["shards"]["shard-00001.h5"]["seeds"][0] == list(trajectory_seeds(0, 2))
    store.verify_dataset(out)
    stamps = {p.name: p.stat().st_mtime_ns for p in store.list_shards(out)}
    # a re-run (same options, in-process) finds everything done and rewrites nothing
    assert main([*args, "--progress", "false"]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in store.list_shards(out)} == stamps


def test_a_second_collection_of_the_same_shards_fails_and_leaves_the_first_alone(tmp_path, capsys):
    """Two ``collect`` runs claiming one shard: the second stops with an error naming it and
    the holder's pid, and removes nothing of the first (its temporary file); a disjoint part
    of the same directory still collects beside it."""
    out = tmp_path / "push"
    holder = subprocess.Popen(
        [sys.executable, "-c", f"import sys; from vf_lightning.data.store import lock_shards\nwith lock_shards({str(out)!r}, ['shard-00000.h5']):\n    print('locked', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        in_progress = out / ".shard-00000.h5.tmp-99999"
        in_progress.write_bytes(b"the first collection's partial shard")
        args = ["--config", str(ROOT / "configs/collect/push.yaml"), *SMALL_ENV, "--num_trajectories", "4", "--trajectory_length", "4", "--trajectories_per_shard", "2", "--output_dir", str(out), "--progress", "false"]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "shard-00000.h5 is being collected by another process" in err and f"pid {holder.pid}" in err
        assert in_progress.read_bytes() == b"the first collection's partial shard"
        assert store.list_shards(out) == []
        # the other half of the shards is free
        assert main([*args, "--shard_index", "1", "--num_shards", "2"]) == 0
        assert [p.name for p in store.list_shards(out)] == ["shard-00001.h5"]
    finally:
        holder.communicate("", timeout=30)
    # once the first collection is gone, the shard can be collected
    assert main(args) == 0
    assert [p.name for p in store.list_shards(out)] == ["shard-00000.h5", "shard-00001.h5"]
    store.verify_dataset(out)


def test_two_workers_write_the_same_data_as_one(tmp_path):  # ~5 s: in the default suite since session 48
    """Seeds depend on the trajectory index, not on the worker: 1 and 2 workers agree."""
    results = {}
    for workers in (1, 2):
        collect(tiny_config(num_trajectories=4, trajectory_length=6, workers=workers), tmp_path / str(workers), progress=False)
        results[workers] = read_all(tmp_path / str(workers))
    assert results[1].keys() == results[2].keys() and len(results[1]) == 4
    for key in results[1]:
        for name in ("images", "actions", "states"):
            np.testing.assert_array_equal(results[1][key][name], results[2][key][name])


def test_print_config_and_bad_cli_input(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--config", str(ROOT / "configs/collect/grasp.yaml"), "--print_config"])
    assert exit_info.value.code in (0, None)
    printed = capsys.readouterr().out
    assert "name: grasp_reflex" in printed and "trajectory_length: 30" in printed
    with pytest.raises(SystemExit) as exit_info:
        main(["--num_shards", "2", "--shard_index", "2", "--output_dir", str(tmp_path / "x")])
    assert exit_info.value.code == 2
    assert "--shard_index 2 must be in 0..1 for --num_shards 2" in capsys.readouterr().err
    assert main([*SMALL_ENV, "--sampler", "{name: gausian}", "--output_dir", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert "'gausian'" in err and "Did you mean 'gaussian'" in err
    assert not (tmp_path / "y" / "manifest.json").exists()


def test_sampler_action_dim_must_match_env(tmp_path):
    config = tiny_config(sampler={"name": "gaussian"})  # 4-dim actions, env takes 5
    with pytest.raises(ValueError, match="produces 4-dimensional actions but the environment's action_space 'xyz_yaw_grasp' takes 5"):
        collect(config, tmp_path, progress=False)
    with pytest.raises(ValueError, match="shard_index must be in 0..2 \\(num_shards=3\\), got 3"):
        collect(tiny_config(), tmp_path, shard_index=3, num_shards=3, progress=False)


def test_resume_split_and_reflex_in_the_stored_data(tmp_path):
    config = tiny_config(num_trajectories=6, trajectories_per_shard=2)
    # two "machines": part 1 of 2 writes shard 1 only
    collect(config, tmp_path, shard_index=1, num_shards=2, progress=False)
    assert [p.name for p in store.list_shards(tmp_path)] == ["shard-00001.h5"]
    assert not store.load_manifest(tmp_path)["counts"]["complete"]
    # part 0 crashed earlier: a stale temp file of shard 0 and a published shard 2 not yet in the manifest
    (tmp_path / ".shard-00000.h5.tmp-12345").write_bytes(b"partial")
    collect(tiny_config(num_trajectories=6, trajectories_per_shard=2), tmp_path / "other", shard_index=0, num_shards=2, progress=False)
    os.link(tmp_path / "other" / "shard-00002.h5", tmp_path / "shard-00002.h5")
    before = {p.name: p.stat().st_mtime_ns for p in store.list_shards(tmp_path)}
    manifest = collect(config, tmp_path, shard_index=0, num_shards=2, progress=False)
    assert manifest["counts"]["complete"] and manifest["counts"]["trajectories"] == 6
    assert not list(tmp_path.glob(".shard-*"))  # the stale temp file is gone
    after = {p.name: p.stat().st_mtime_ns for p in store.list_shards(tmp_path)}
    assert after["shard-00001.h5"] == before["shard-00001.h5"] and after["shard-00002.h5"] == before["shard-00002.h5"]
    data = read_all(tmp_path)
    assert sorted(data) == [store.trajectory_key(i) for i in range(6)]  # no duplicates, none missing
    store.verify_dataset(tmp_path)
    # the stored gripper commands follow the reflex: close whenever z_t + dz_t < threshold
    for traj in data.values():
        target_height = traj["states"][:-1, 2] + traj["actions"][:, 2]
        assert np.all(traj["actions"][target_height < 0.03, -1] == 1.0)
        assert traj["actions"].shape == (7, 5) and traj["images"].shape == (8, 2, 32, 32, 3)
    # ... exactly: the spec's sampler, reset with the stored seed and acting on the stored
    # states, gives the stored gripper commands step by step (close, hold, release)
    from vf_lightning.registry import build

    sampler = build("samplers", store.load_manifest(tmp_path)["spec"]["sampler"])
    commands = []
    for index, key in enumerate(sorted(data)):
        traj = data[key]
        assert traj["sampler_seed"] == trajectory_seeds(0, index)[1]
        sampler.reset(traj["sampler_seed"])
        replayed = np.array([sampler.act(state)[-1] for state in traj["states"][:-1]], dtype=np.float32)
        np.testing.assert_array_equal(traj["actions"][:, -1], replayed, err_msg=key)
        commands.append(replayed)
    assert set(np.concatenate(commands).tolist()) == {-1.0, 1.0}  # both open and close occur
    with pytest.raises(ManifestMismatchError, match="seed: 0 != 1"):
        collect(tiny_config(num_trajectories=6, trajectories_per_shard=2, seed=1), tmp_path, progress=False)
    # a finished shard copied into a directory without manifest is checked and adopted
    fresh, other_seed = tmp_path / "fresh", tmp_path / "other_seed"
    for directory in (fresh, other_seed):
        directory.mkdir()
        os.link(tmp_path / "shard-00001.h5", directory / "shard-00001.h5")
    with pytest.raises(ManifestMismatchError, match="shard-00001.h5 was collected with a different specification: seed: 0 != 1"):
        collect(tiny_config(num_trajectories=6, trajectories_per_shard=2, seed=1), other_seed, shard_index=1, num_shards=3, progress=False)
    manifest = collect(config, fresh, shard_index=1, num_shards=3, progress=False)
    assert manifest["shards"]["shard-00001.h5"]["sha256"] == store.sha256_file(tmp_path / "shard-00001.h5")
    assert manifest["shapes"]["images"] == [8, 2, 32, 32, 3]


def test_datamodule_collects_when_path_is_missing(tmp_path, caplog):
    target = tmp_path / "auto"
    dm = PlayDataModule(data_dir=str(target), context_frames=2, horizon=3, batch_size=2, num_workers=1, val_fraction=0.25, collection=tiny_config())
    with caplog.at_level("INFO", logger="vf_lightning"):
        dm.prepare_data()
    assert "collecting 4 trajectories" in caplog.text
    assert store.load_manifest(target)["counts"]["complete"]
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["images"].shape == (2, 5, 2, 3, 32, 32)
    assert batch["actions"].shape == (2, 4, 5) and batch["states"].shape == (2, 5, 5)
    dm.teardown()


def test_a_time_limit_shorter_than_a_trajectory_is_refused(tmp_path):
    """dm_control ends the episode at time_limit and resets the scene on the next step,
    ignoring its action: validate refuses such a collection, and collect_trajectory stops."""
    from vf_lightning.data.collect import collect_trajectory, make_env
    from vf_lightning.registry import build

    short = TabletopConfig(image_height=16, image_width=16, num_objects=1, cameras=("front",), time_limit=0.1)
    config = CollectionConfig(env=short, trajectory_length=6, num_trajectories=1, trajectories_per_shard=1)
    with pytest.raises(ValueError, match=r"env.time_limit=0.1 s is shorter than a trajectory: trajectory_length=6 frames .* = 0.25 s; set env.time_limit >= 0.25 or inf"):
        config.validate()
    with pytest.raises(ValueError, match="env.time_limit=0.1"):
        collect(config, tmp_path / "short", progress=False)
    assert not (tmp_path / "short" / "manifest.json").exists()
    CollectionConfig(env=TabletopConfig(time_limit=0.25), trajectory_length=6).validate()  # exactly long enough
    env = make_env(short)
    try:
        with pytest.raises(RuntimeError, match=r"ended the episode at frame 2 of trajectory 0, before its last frame 5 .*time_limit=0.1"):
            collect_trajectory(env, build("samplers", dict(DEFAULT_SAMPLER)), 6, 0, 0)
    finally:
        env.close()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"compression_level": 42}, r"compression_level must be in 0..9 for compression='gzip' .*got 42"),
        ({"compression_level": -1}, r"compression_level must be in 0..9 for compression='gzip' .*got -1"),
        ({"seed": -3}, r"seed must be an integer >= 0 .*got -3"),
    ],
)
def test_bad_compression_level_and_seed_are_refused_before_the_manifest_is_written(tmp_path, overrides, message):
    with pytest.raises(ValueError, match=message):
        collect(tiny_config(**overrides), tmp_path, progress=False)
    assert not (tmp_path / "manifest.json").exists()
    CollectionConfig(compression="lzf", compression_level=42).validate()  # lzf has no level (the writer ignores it)


def test_a_manifest_without_shards_or_shard_files_is_replaced_by_a_new_spec(tmp_path):
    """A run that failed before writing data leaves a manifest listing no shards: a rerun with
    another spec replaces it. One with a shard (or a shard's temporary file) is still refused."""
    failed = tiny_config(compression_level=5, num_trajectories=2)
    store.update_manifest(tmp_path, failed.spec())  # what a run that failed after this step left
    manifest = collect(tiny_config(num_trajectories=2), tmp_path, progress=False)
    assert manifest["spec"]["compression_level"] == 4 and manifest["counts"]["complete"]
    store.verify_dataset(tmp_path)
    with pytest.raises(ManifestMismatchError, match="compression_level: 4 != 5"):
        collect(failed, tmp_path, progress=False)  # this one holds data
    busy = tmp_path / "busy"
    store.update_manifest(busy, failed.spec())
    (busy / ".shard-00000.h5.tmp-4242").write_bytes(b"another run's shard in progress")
    with pytest.raises(ManifestMismatchError, match="compression_level: 5 != 4"):
        collect(tiny_config(num_trajectories=2), busy, progress=False)


def test_stored_actions_are_the_executed_ones_when_the_sampler_is_wider_than_the_env(tmp_path):
    """A Gaussian sampler with std 0.2 and bounds +-0.3 in an env taking |dx|, |dy| <= 0.05:
    the stored actions are the clipped ones the env executed, so replaying them reproduces
    the stored states."""
    from vf_lightning.data.collect import make_env

    env_config = TabletopConfig(image_height=16, image_width=16, num_objects=1, cameras=("front",))
    wide = {"name": "gaussian", "std": [0.2, 0.2], "action_repeat": 1, "low": [-0.3, -0.3], "high": [0.3, 0.3]}
    config = CollectionConfig(env=env_config, sampler=wide, num_trajectories=2, trajectory_length=8, trajectories_per_shard=2)
    collect(config, tmp_path, progress=False)
    data = read_all(tmp_path)
    actions = np.concatenate([t["actions"] for t in data.values()])
    assert np.abs(actions).max() <= np.float32(0.05)
    assert (np.abs(actions) == np.float32(0.05)).mean() > 0.5  # most draws were clipped
    env = make_env(env_config)
    try:
        for index, traj in enumerate(data.values()):
            env.reset(seed=trajectory_seeds(0, index)[0])
            states = [env.step(a).observation["state"] for a in traj["actions"]]
            np.testing.assert_array_equal(np.stack(states), traj["states"][1:])
    finally:
        env.close()


def test_cli_collects_in_a_scene_with_a_moved_camera_and_another_friction(tmp_path):
    """Scene knobs set on the command line reach the rendered frames and the manifest's spec;
    the same directory then refuses the default scene, naming the fields."""
    out, ref = tmp_path / "slippery", tmp_path / "default"
    common = ["--config", str(ROOT / "configs/collect/push.yaml"), "--env.image_height", "16", "--env.image_width", "16",
              "--num_trajectories", "2", "--trajectory_length", "3", "--trajectories_per_shard", "2", "--progress", "false"]
    scene = ["--env.table_friction", "[0.3, 0.005, 0.0001]",
             "--env.camera_placements", "{front: {position: [0.05, -0.45, 0.6], target: [0, 0, 0], fovy: 45}}"]
    result = run_cli(*common, *scene, "--output_dir", str(out))
    assert result.returncode == 0, result.stderr
    env = json.loads((out / "manifest.json").read_text())["spec"]["env"]
    assert env["table_friction"] == [0.3, 0.005, 0.0001]
    assert env["camera_placements"] == {"front": {"position": [0.05, -0.45, 0.6], "target": [0.0, 0.0, 0.0], "fovy": 45.0}}
    assert main([*common, "--output_dir", str(ref)]) == 0
    assert "table_friction" not in json.loads((ref / "manifest.json").read_text())["spec"]["env"]
    moved, default = read_all(out), read_all(ref)
    key = sorted(moved)[0]
    # the same seeds: same actions, the front view (V index 0) from elsewhere, the side view the same at step 0
    np.testing.assert_array_equal(moved[key]["actions"], default[key]["actions"])
    assert np.abs(moved[key]["images"][0, 0].astype(int) - default[key]["images"][0, 0]).mean() > 5
    np.testing.assert_array_equal(moved[key]["images"][0, 1], default[key]["images"][0, 1])
    refused = run_cli(*common, "--output_dir", str(out))
    assert refused.returncode == 2
    assert "env.camera_placements" in refused.stderr and "env.table_friction" in refused.stderr


def test_data_collected_before_the_placement_gap_is_not_extended_with_it(tmp_path):
    """A manifest without ``placement_gap`` (data collected before it, or with ``null``) reads
    as the old placement: a default collection into it is refused, naming the field, and the
    data already there is untouched."""
    out = tmp_path / "old"
    old = tiny_config(env=TabletopConfig(image_height=32, image_width=32, num_objects=2, action_space="xyz_yaw_grasp", placement_gap=None))
    collect(old, out, progress=False)
    assert "placement_gap" not in store.load_manifest(out)["spec"]["env"]
    before = {p.name: p.read_bytes() for p in store.list_shards(out)}
    with pytest.raises(ManifestMismatchError, match=r"env.placement_gap: None != 0.005"):
        collect(tiny_config(num_trajectories=6), out, progress=False)
    assert {p.name: p.read_bytes() for p in store.list_shards(out)} == before
    store.verify_dataset(out)


def test_the_same_sampler_written_another_way_resumes_the_collection(tmp_path, caplog):
    """A sampler rewritten as ``init_args``, as a ``class_path`` or with a default spelled out
    builds the same sampler: a rerun with it resumes the collection, keeping the manifest's own
    wording, while another value of one argument is still refused and nothing is written."""
    from vf_lightning.registry import resolved_spec

    first = tiny_config(num_trajectories=4, trajectories_per_shard=2)
    collect(first, tmp_path, shard_index=0, num_shards=2, progress=False)  # stopped after shard 0
    recorded = store.load_manifest(tmp_path)["spec"]
    assert store.load_manifest(tmp_path)["sampler_resolved"] == resolved_spec("samplers", first.sampler)
    args = {k: v for k, v in first.sampler.items() if k != "name"}
    rewritten = {"class_path": "vf_lightning.sampling.grasp_reflex.GraspReflexSampler", "init_args": {**args, "action_repeat": 3}}
    assert resolved_spec("samplers", rewritten) == resolved_spec("samplers", first.sampler)  # action_repeat 3: its default
    # judged against what the sampler resolved to when the collection began: had a default
    # changed since (here: the record says release_probability 0.2), the rewording is refused
    manifest_path = tmp_path / store.MANIFEST_NAME
    kept = manifest_path.read_text()
    changed = json.loads(kept)
    changed["sampler_resolved"]["init_args"]["release_probability"] = 0.2
    manifest_path.write_text(json.dumps(changed))
    with pytest.raises(ManifestMismatchError, match=r"build differs in: init_args.release_probability: 0.2 != 0.1$"):
        collect(tiny_config(num_trajectories=4, trajectories_per_shard=2, sampler=rewritten), tmp_path, progress=False)
    del changed["sampler_resolved"]  # a manifest from before the record: compared as written
    manifest_path.write_text(json.dumps(changed))
    with pytest.raises(ManifestMismatchError, match=r"sampler.class_path: None != "):
        collect(tiny_config(num_trajectories=4, trajectories_per_shard=2, sampler=rewritten), tmp_path, progress=False)
    manifest_path.write_text(kept)
    nested = {"name": "grasp_reflex", "init_args": {**args, "z_threshold": 0.04}}
    with pytest.raises(ManifestMismatchError, match=r"sampler.init_args: None != \{.*What the samplers build differs in: init_args.z_threshold: 0.03 != 0.04$"):
        collect(tiny_config(num_trajectories=4, trajectories_per_shard=2, sampler=nested), tmp_path, progress=False)
    assert [p.name for p in store.list_shards(tmp_path)] == ["shard-00000.h5"]
    manifest = collect(tiny_config(num_trajectories=4, trajectories_per_shard=2, sampler=rewritten), tmp_path, progress=False)
    assert manifest["counts"]["complete"] and manifest["counts"]["trajectories"] == 4
    assert manifest["spec"] == recorded  # as first written
    with h5py.File(tmp_path / "shard-00001.h5") as fh:  # the new shard records the manifest's wording
        assert json.loads(fh.attrs["spec"])["sampler"] == recorded["sampler"]
    reference = tmp_path / "reference"  # the same data as one uninterrupted run of the first config
    collect(first, reference, progress=False)
    resumed, whole = read_all(tmp_path), read_all(reference)
    assert sorted(resumed) == sorted(whole)
    for key, traj in whole.items():
        np.testing.assert_array_equal(resumed[key]["actions"], traj["actions"])
    with pytest.raises(ValueError, match=r"GraspReflexSampler: got an unexpected keyword argument 'stdd'"):
        resolved_spec("samplers", {"name": "grasp_reflex", "stdd": 1})
    # fit's data module takes the rewritten collection as the data set's own, and another one not
    for sampler, warned in ((rewritten, False), (nested, True)):
        caplog.clear()
        dm = PlayDataModule(data_dir=str(tmp_path), context_frames=2, horizon=3, batch_size=1, num_workers=0,
                            collection=tiny_config(num_trajectories=4, trajectories_per_shard=2, sampler=sampler))
        with caplog.at_level("WARNING", logger="vf_lightning"):
            dm.prepare_data()
        assert ("collected with a different spec" in caplog.text) is warned
