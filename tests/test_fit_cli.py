"""``python -m vf_lightning fit`` end to end in subprocesses: tiny fit, resume from last.ckpt, DDP.

The DataModule collects 4 trajectories at 32x32 into the temporary run directory the first
time (tests/configs/sna_tiny.yaml); fit and resume share that directory. The 2-process DDP
run takes ~30 s here (not marked slow).
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

CONFIG = Path(__file__).parent / "configs" / "sna_tiny.yaml"
REPO = Path(__file__).resolve().parents[1]
REBUILD = REPO / "benchmarks" / "rebuild_push_stack.sh"


def print_config(configs: list[str], env: dict | None = None, extra: tuple[str, ...] = ()) -> dict:
    """The config ``fit --config C1 --config C2 ... [EXTRA] --print_config`` resolves, parsed."""
    import yaml
    from config_worker import run_cli

    argv = ["fit", *(a for c in configs for a in ("--config", c)), *extra, "--print_config"]
    proc = run_cli(argv, env=env, cwd=REPO)  # one long-lived CLI process for every resolution (tests/config_worker.py)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return yaml.safe_load(proc.stdout)

def run_fit(cwd: Path, *extra: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, WANDB_MODE="disabled", OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    env.setdefault("MUJOCO_GL", "egl")
    cmd = [sys.executable, "-m", "vf_lightning", "fit", "--config", str(CONFIG), *extra]
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise AssertionError(
            f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
        )
    return proc


def ckpt_step(path: Path) -> int:
    return int(torch.load(path, map_location="cpu", weights_only=True)["global_step"])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("sna_fit")


def test_fit_writes_checkpoints_metrics_and_video(run_dir):
    run_fit(run_dir)
    last = run_dir / "outputs" / "checkpoints" / "last.ckpt"
    assert last.is_file() and ckpt_step(last) == 2
    assert list((run_dir / "outputs" / "checkpoints").glob("best-*.ckpt"))
    metrics = list((run_dir / "outputs" / "csv").glob("version_*/metrics.csv"))
    assert metrics
    rows = list(csv.DictReader(metrics[0].open()))
    psnr = [float(r["val/psnr"]) for r in rows if r.get("val/psnr")]
    copy = [float(r["val/psnr_copy_last"]) for r in rows if r.get("val/psnr_copy_last")]
    assert psnr and copy and all(5 < p < 80 for p in psnr + copy)
    assert any(
        r.get("val_step/psnr_03") for r in rows
    )  # per-step metrics for the 3 predicted frames
    assert list((run_dir / "outputs" / "csv").glob("version_*/media/predictions_step*.gif"))
    # the checkpoint records the scene its data came from (checked by `evaluate`)
    scene = torch.load(last, map_location="cpu", weights_only=False)["PlayDataModule"]["data_env"]
    assert scene["image_height"] == 32 and scene["object_scale"] == 1.5
    # the checkpoint rebuilds a predictor for planning
    from vf_lightning.models.video_prediction import load_predictor

    net = load_predictor(last)
    assert net.variant == "sna" and net.action_dim == 2 and not net.training
    out = net.rollout(torch.rand(1, 2, 2, 3, 32, 32), None, torch.zeros(5, 3, 2))
    assert out.images.shape == (5, 3, 2, 3, 32, 32)
    # bf16-mixed (the config) runs as configured only where the CPU has native bf16; elsewhere
    # the CLI trains in 32-true (bf16_fallback) and the saved config records what ran
    import yaml

    from vf_lightning.precision import native_bf16

    saved = yaml.safe_load(next((run_dir / "outputs" / "csv").glob("version_*/config.yaml")).read_text())
    assert saved["bf16_fallback"] is True
    assert saved["trainer"]["precision"] == ("bf16-mixed" if native_bf16("cpu") else "32-true")


def test_validate_reports_a_checkpoints_held_out_metrics(run_dir):
    """``validate --config C --ckpt_path CKPT`` (README "Commands"): one validation epoch of the
    saved weights, the same PSNR as the fit's last validation of them."""
    last = run_dir / "outputs" / "checkpoints" / "last.ckpt"
    if not last.is_file():
        run_fit(run_dir)
    env = dict(os.environ, WANDB_MODE="disabled", OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    env.setdefault("MUJOCO_GL", "egl")
    cmd = [sys.executable, "-m", "vf_lightning", "validate", "--config", str(CONFIG), "--ckpt_path", str(last),
           "--trainer.logger", "false"]
    proc = subprocess.run(cmd, cwd=run_dir, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    import re

    found = re.search(r"val/psnr\s+([0-9.]+)\s*$", proc.stdout, re.M)  # the "Validate metric" table
    assert found, proc.stdout[-3000:]
    metrics = next((run_dir / "outputs" / "csv").glob("version_*/metrics.csv"))
    fitted = [float(r["val/psnr"]) for r in csv.DictReader(metrics.open()) if r.get("val/psnr")]
    assert float(found.group(1)) == pytest.approx(fitted[-1], abs=0.01)


def test_resume_from_last_ckpt_continues_training(run_dir):
    last = run_dir / "outputs" / "checkpoints" / "last.ckpt"
    if not last.is_file():
        run_fit(run_dir)
    before = torch.load(last, map_location="cpu", weights_only=True)
    proc = run_fit(run_dir, "--ckpt_path", "last", "--trainer.max_steps", "4")
    assert "Restoring states from the checkpoint" in proc.stdout + proc.stderr
    after = torch.load(last, map_location="cpu", weights_only=True)
    assert after["global_step"] == 4 and before["global_step"] == 2
    changed = [
        k
        for k in before["state_dict"]
        if not torch.equal(before["state_dict"][k], after["state_dict"][k])
    ]
    assert changed, "weights did not change after resuming"


def test_resume_past_max_time_fails_with_a_clear_error(run_dir):
    """A checkpoint that already trained longer than trainer.max_time: an error, not a silent stop."""
    last = run_dir / "outputs" / "checkpoints" / "last.ckpt"
    if not last.is_file():
        run_fit(run_dir)
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    ckpt.setdefault("callbacks", {})["Timer"] = {"time_elapsed": {"train": 7200.0}}
    old = run_dir / "two_hours.ckpt"
    torch.save(ckpt, old)
    step_before = ckpt_step(last)
    with pytest.raises(AssertionError) as err:
        run_fit(run_dir, "--ckpt_path", str(old), "--trainer.max_steps", "6", "--trainer.max_time", "00:01:00:00")
    assert "trainer.max_time 1:00:00 is already used up" in str(err.value)
    assert "trained for 2:00:00" in str(err.value) and "--trainer.max_time" in str(err.value)
    assert ckpt_step(last) == step_before  # nothing trained, nothing overwritten


def test_ddp_two_cpu_processes(run_dir):
    cwd = run_dir / "ddp"
    cwd.mkdir(exist_ok=True)
    proc = run_fit(
        cwd,
        "--trainer.strategy",
        "ddp",
        "--trainer.accelerator",
        "cpu",
        "--trainer.devices",
        "2",
        timeout=1800,
    )
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in proc.stdout + proc.stderr
    assert ckpt_step(cwd / "outputs" / "checkpoints" / "last.ckpt") == 2


@pytest.mark.parametrize("out", [None, "device_out"])
def test_gpu_planning_config_writes_where_the_device_returns_files(tmp_path, out):
    """configs/sna_planning_gpu.yaml (benchmarks/device/train_sna_gpu.sh) puts every output under
    $OUT when it is set (the device folder whose files come back), else under outputs/sna_gpu."""

    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("OUT", None)
    if out is not None:
        env["OUT"] = str(tmp_path / out)
    configs = ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_planning_gpu.yaml"]
    cfg = print_config(configs, env)
    root = str(tmp_path / out) if out is not None else "outputs/sna_gpu"
    trainer = cfg["trainer"]
    assert trainer["accelerator"] == "gpu" and trainer["default_root_dir"] == root
    assert trainer["logger"]["init_args"]["save_dir"] == root
    dirs = [c["init_args"]["dirpath"] for c in trainer["callbacks"] if "dirpath" in c.get("init_args", {})]
    assert dirs == [f"{root}/snapshots", f"{root}/checkpoints"]
    assert cfg["data"]["init_args"]["batch_size"] == 32 and cfg["data"]["init_args"]["data_dir"] == "data/push_device"
    assert cfg["model"]["init_args"]["track_weight"] == 0.005 and cfg["model"]["init_args"]["net"]["init_args"]["ngf"] == 8
    assert cfg["model"]["init_args"]["gripper_track_weight"] == 0.0005 and cfg["data"]["init_args"]["gripper_track"] is True


def test_gpu_action_map_overlay_adds_the_maps_and_keeps_the_device_outputs(tmp_path):
    """configs/sna_action_maps_gpu.yaml, layered last on the device run's configs
    (benchmarks/device/README.md), turns the maps and the camera matrices on and changes only
    the loss weights it names."""

    env = dict(os.environ, PYTHONPATH=str(REPO), OUT=str(tmp_path / "device_out"))
    configs = ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_planning_gpu.yaml", "configs/sna_action_maps_gpu.yaml"]
    cfg = print_config(configs, env)
    model, data = cfg["model"]["init_args"], cfg["data"]["init_args"]
    assert model["net"]["init_args"]["action_map_sigma"] == 1.5 and data["camera_matrices"] is True
    assert model["track_still_weight"] == 2.0 and model["gripper_track_weight"] == 0.0002
    assert model["track_weight"] == 0.005 and model["schedule_sampling_k"] == 400.0  # the GPU run's, untouched
    assert cfg["trainer"]["default_root_dir"] == str(tmp_path / "device_out") and data["batch_size"] == 32


def test_scratch_action_map_config_is_the_fine_tune_chains_end_state(tmp_path):
    """configs/sna_action_maps_scratch.yaml, layered last on the CPU planning configs, trains
    the action-map predictor from step 0 with the loss weights session 13 settled on (not the
    fine-tune's), scheduled sampling from teacher forcing, and the from-scratch learning rate."""

    configs = ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_action_maps.yaml", "configs/sna_action_maps_scratch.yaml"]
    cfg = print_config(configs)
    model, data = cfg["model"]["init_args"], cfg["data"]["init_args"]
    assert model["net"]["init_args"]["action_map_sigma"] == 1.5 and model["net"]["init_args"]["action_film"] is True
    assert (model["track_weight"], model["track_still_weight"], model["gripper_track_weight"]) == (0.003, 2.0, 0.0002)
    assert model["schedule_sampling_k"] == 300.0 and model["schedule_sampling_floor"] == 0.25
    assert model["lr"] == 0.001 and model["lr_decay_steps"] == [1800, 2600] and model.get("init_checkpoint") is None
    assert data["camera_matrices"] is True and data["gripper_track"] is True and data["motion_weight"] == 4.0
    assert cfg["trainer"]["max_steps"] == 2600


PLANNING_STACK = ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_action_maps.yaml",
                  "configs/sna_action_maps_scratch.yaml"]


@pytest.fixture(scope="module")
def planning_stacks() -> tuple[dict, dict]:
    """The resolved SNA planning stack and the same with configs/dna_action_maps_scratch.yaml last."""
    return print_config(PLANNING_STACK), print_config([*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml"])


def test_dna_planning_config_differs_from_the_sna_stack_only_in_variant_and_output(planning_stacks):
    """configs/dna_action_maps_scratch.yaml, layered last on the SNA planning stack, trains the
    multiobj suite's DNA row exactly like the SNA row's predictor: every data, model and
    trainer setting is the same except ``variant: dna`` and the output folder, and no callback
    writes into the SNA run's folder."""

    import copy

    a, b = copy.deepcopy(planning_stacks)
    assert a["model"]["init_args"]["net"]["init_args"]["variant"] == "sna"
    assert b["model"]["init_args"]["net"]["init_args"]["variant"] == "dna"
    assert b["trainer"]["default_root_dir"] == "outputs/dna_action_maps"
    dirs = [cb["init_args"]["dirpath"] for cb in b["trainer"]["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs and all(d.startswith("outputs/dna_action_maps/") for d in dirs)
    assert b["trainer"]["logger"]["init_args"]["save_dir"] == "outputs/dna_action_maps"
    # The same callbacks apart from their folders.
    def strip(cbs):
        return [{**cb, "init_args": {k: v for k, v in cb.get("init_args", {}).items() if k != "dirpath"}} for cb in cbs]
    assert strip(a["trainer"]["callbacks"]) == strip(b["trainer"]["callbacks"])
    for cfg in (a, b):
        cfg["model"]["init_args"]["net"]["init_args"].pop("variant")
        for key in ("default_root_dir", "logger", "callbacks"):
            cfg["trainer"].pop(key)
    assert a == b


def test_dna_finetune_starts_from_the_dna_stacks_weights_and_changes_only_its_schedule_and_track_weight(planning_stacks):
    """configs/dna_action_maps_finetune.yaml, layered last on the DNA stack, starts a new run
    from the weights the DNA stack saves, writes into its own folder (never the DNA run's), and
    changes only the schedule, the learning rate and the track weight: the data, the network
    and every other loss are the DNA stack's."""
    import copy

    dna = copy.deepcopy(planning_stacks[1])
    tuned = print_config([*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"])
    model = tuned["model"]["init_args"]
    assert model["init_checkpoint"] == last_checkpoint(dna) == "outputs/dna_action_maps/checkpoints/last.ckpt"
    assert model["track_weight"] == 0.01 > dna["model"]["init_args"]["track_weight"]
    assert model["schedule_sampling_k"] == 0.0 and model["schedule_sampling_floor"] == dna["model"]["init_args"]["schedule_sampling_floor"]
    assert model["lr"] == 0.0003 and model["lr_decay_steps"] == [1000, 2500] and model["end_lr"] == 0.00003
    assert tuned["trainer"]["max_steps"] == 2500
    dirs = [cb["init_args"]["dirpath"] for cb in tuned["trainer"]["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs and all(d.startswith("outputs/dna_finetune/") for d in dirs)
    assert tuned["trainer"]["logger"]["init_args"]["save_dir"] == tuned["trainer"]["default_root_dir"] == "outputs/dna_finetune"
    for cfg in (dna, tuned):
        for key in ("init_checkpoint", "track_weight", "schedule_sampling_k", "lr", "lr_decay_steps", "end_lr"):
            cfg["model"]["init_args"].pop(key, None)
        for key in ("default_root_dir", "logger", "callbacks", "max_steps", "max_time"):
            cfg["trainer"].pop(key)
    assert dna == tuned


def test_one_run_folder_moves_the_logger_and_every_checkpoint(tmp_path):
    """The shipped configs name a run's folder once (trainer.default_root_dir); the logger and
    the checkpoints write under ${trainer.default_root_dir}, resolved on the merged config
    (parser mode omegaconf+). So --trainer.default_root_dir on the command line moves all of
    them, and no config repeats its folder."""
    import yaml

    root = str(tmp_path / "mine")
    cfg = print_config([*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"],
                       extra=("--trainer.default_root_dir", root))
    trainer = cfg["trainer"]
    assert trainer["default_root_dir"] == trainer["logger"]["init_args"]["save_dir"] == root
    dirs = [cb["init_args"]["dirpath"] for cb in trainer["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs == [f"{root}/checkpoints"] * 2 and last_checkpoint(cfg) == f"{root}/checkpoints/last.ckpt"
    for path in sorted((REPO / "configs").glob("*.yaml")):
        trainer = (yaml.safe_load(path.read_text()) or {}).get("trainer") or {}
        folder = trainer.get("default_root_dir")
        writes = "logger" in trainer or any((cb.get("init_args") or {}).get("dirpath") for cb in trainer.get("callbacks") or [])
        assert folder is not None or not writes, f"{path} names a logger or checkpoint folder but no trainer.default_root_dir"
        if folder is None:
            continue
        assert "logger" not in trainer or trainer["logger"]["init_args"]["save_dir"] == "${trainer.default_root_dir}", path
        for cb in trainer.get("callbacks") or []:
            dirpath = (cb.get("init_args") or {}).get("dirpath")
            assert dirpath is None or dirpath.startswith("${trainer.default_root_dir}/"), (path, dirpath)


def last_checkpoint(cfg: dict) -> str:
    """Where a resolved fit config's ``save_last`` ModelCheckpoint writes ``last.ckpt``."""
    dirs = {cb["init_args"]["dirpath"] for cb in cfg["trainer"]["callbacks"] if cb.get("init_args", {}).get("save_last")}
    assert len(dirs) == 1, dirs
    return f"{dirs.pop()}/last.ckpt"


def test_cpu_benchmarks_read_the_checkpoints_the_planning_stacks_write(planning_stacks):
    """``evaluate --config configs/benchmark/push_cpu.yaml`` without overrides plans with the DNA
    planning predictor fine-tuned by configs/dna_action_maps_finetune.yaml (session 25), and multiobj_cpu.yaml's sna and dna rows read the SNA and
    DNA stacks' ``last.ckpt``: a fresh checkout that trains with the documented commands
    evaluates what it trained, not a stale or missing path."""
    import yaml

    sna, dna = (last_checkpoint(cfg) for cfg in planning_stacks)
    assert sna == "outputs/sna_action_maps/checkpoints/last.ckpt"
    assert dna == "outputs/dna_action_maps/checkpoints/last.ckpt"
    tuned = last_checkpoint(print_config([*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"]))
    assert tuned == "outputs/dna_finetune/checkpoints/last.ckpt"
    push = yaml.safe_load((REPO / "configs/benchmark/push_cpu.yaml").read_text())
    assert push["predictor"]["checkpoint"] == tuned  # session 25: the fine-tuned DNA plans the push suite
    multiobj = yaml.safe_load((REPO / "configs/benchmark/multiobj_cpu.yaml").read_text())
    rows = {row["name"]: row for row in multiobj["rows"]}
    assert multiobj["predictor"]["checkpoint"] == sna and "checkpoint" not in rows["sna"]
    assert rows["dna"]["checkpoint"] == dna


def test_relative_benchmarks_read_the_checkpoints_the_caml_and_dsae_configs_write(planning_stacks):
    """The relative suites' classifier and DSAE rows load what ``fit --config configs/caml.yaml``
    and ``fit --config configs/dsae.yaml`` write, the two configs render one data set (the
    same data settings, so the files are shared), and relative_cpu.yaml plans with the push
    planning predictor."""
    import yaml

    caml, dsae = print_config(["configs/caml.yaml"]), print_config(["configs/dsae.yaml"])
    assert caml["data"] == dsae["data"]
    assert last_checkpoint(caml) == "outputs/caml/checkpoints/last.ckpt" and last_checkpoint(dsae) == "outputs/dsae/checkpoints/last.ckpt"
    root = "/tmp/elsewhere"  # one override moves the logs and the checkpoints of both
    for config in ("configs/caml.yaml", "configs/dsae.yaml"):
        moved = print_config([config], extra=("--trainer.default_root_dir", root))["trainer"]
        assert moved["logger"]["init_args"]["save_dir"] == root and last_checkpoint({"trainer": moved}) == f"{root}/checkpoints/last.ckpt"
    assert caml["model"]["init_args"]["head"] == "distance" and caml["model"]["init_args"]["inner_parameters"] == "fc"
    for name in ("relative.yaml", "relative_cpu.yaml"):
        cfg = yaml.safe_load((REPO / "configs/benchmark" / name).read_text())
        costs = {row["name"]: row.get("cost", {}) for row in cfg["rows"]}
        assert costs["classifier"]["checkpoint"] == last_checkpoint(caml), name
        assert costs["dsae_latent_distance"]["init_args"]["checkpoint"] == last_checkpoint(dsae), name
    rel_cpu = yaml.safe_load((REPO / "configs/benchmark/relative_cpu.yaml").read_text())
    assert rel_cpu["predictor"]["checkpoint"] == last_checkpoint(planning_stacks[1])


def test_resume_trains_with_the_settings_given_not_the_checkpoints(run_dir):
    """Lightning would parse the checkpoint's hyperparameters over the command line; ours keeps
    the command line's and names each difference."""
    last = run_dir / "outputs" / "checkpoints" / "last.ckpt"
    if not last.is_file():
        run_fit(run_dir)
    old = run_dir / "resume_settings.ckpt"
    old.write_bytes(last.read_bytes())
    saved = torch.load(old, map_location="cpu", weights_only=True)["hyper_parameters"]["tv_weight"]
    proc = run_fit(run_dir, "--ckpt_path", str(old), "--trainer.max_steps", str(ckpt_step(old) + 1),
                   "--model.init_args.tv_weight", "0.0042")
    assert f"tv_weight: checkpoint {saved!r}, config 0.0042" in proc.stderr
    resumed = torch.load(last, map_location="cpu", weights_only=True)
    assert resumed["hyper_parameters"]["tv_weight"] == 0.0042 and resumed["global_step"] == ckpt_step(old) + 1


@pytest.mark.parametrize(
    "configs",
    [
        ["configs/registration.yaml"],
        ["configs/sna.yaml"],
        ["configs/sna_grasp.yaml"],
        ["configs/dna.yaml"],
        ["configs/sna.yaml", "configs/sna_planning.yaml"],
        ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_action_maps.yaml"],
        ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_action_maps.yaml", "configs/sna_action_maps_scratch.yaml"],
        ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_action_maps.yaml", "configs/sna_action_maps_scratch.yaml",
         "configs/dna_action_maps_scratch.yaml"],
        ["configs/sna.yaml", "configs/sna_planning.yaml", "configs/sna_action_maps.yaml", "configs/sna_action_maps_scratch.yaml",
         "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"],
    ],
    ids=lambda c: "+".join(Path(p).stem for p in c),
)
def test_shipped_configs_save_the_final_weights(configs):
    """Lightning refreshes ``last.ckpt`` only when its step-triggered ModelCheckpoint saves, not
    when ``max_steps`` ends the run (session 17: the registration config saved every 300 steps
    of 2000, so its last 200 steps were lost). Each shipped stack's ``last.ckpt`` callback must
    fire on the final step."""

    trainer = print_config(configs)["trainer"]
    max_steps = trainer["max_steps"]
    savers = [
        cb["init_args"]
        for cb in trainer["callbacks"]
        if cb["class_path"].endswith("ModelCheckpoint") and cb["init_args"].get("save_last")
    ]
    assert savers, f"{configs}: no ModelCheckpoint with save_last"
    for args in savers:
        every = args.get("every_n_train_steps")
        if every:
            assert max_steps % every == 0, (
                f"{configs}: last.ckpt is saved every {every} steps, which max_steps {max_steps} is not a multiple of"
            )


def test_multitask_config_trains_the_push_dna_recipe_on_the_grasp_and_cloth_collections(planning_stacks):
    """configs/dna_multitask.yaml: the push DNA stack's network and losses with 5-d actions
    (the commanded height drawn in the action maps), on the two collections that
    configs/collect/grasp.yaml and cloth.yaml write (embedded copies, checked equal), and
    multitask_cpu.yaml plans with the checkpoint it writes."""
    import yaml

    mt = print_config(["configs/dna_multitask.yaml"])
    push = planning_stacks[1]
    net, push_net = mt["model"]["init_args"]["net"]["init_args"], push["model"]["init_args"]["net"]["init_args"]
    assert net["action_dim"] == 5 and net["action_map_z_limits"] == [0.002, 0.2]
    own = {"action_dim", "action_scale", "action_map_z_limits"}
    assert {k: v for k, v in net.items() if k not in own} == {k: v for k, v in push_net.items() if k not in own}
    schedule = {"net", "lr_decay_steps"}
    assert {k: v for k, v in mt["model"]["init_args"].items() if k not in schedule} == {
        k: v for k, v in push["model"]["init_args"].items() if k not in schedule
    }
    data = mt["data"]["init_args"]
    assert data["data_dir"] == ["data/grasp", "data/cloth"]
    for name, spec in zip(("grasp", "cloth"), data["collection"]):
        standalone = print_collect_config(f"configs/collect/{name}.yaml")
        for key in ("env", "sampler", "num_trajectories", "trajectory_length", "trajectories_per_shard", "seed"):
            assert spec[key] == standalone[key], (name, key)
    for key in ("motion_weight", "object_tracks", "gripper_track", "camera_matrices", "batch_size"):
        assert data[key] == push["data"]["init_args"][key], key
    bench = yaml.safe_load((REPO / "configs/benchmark/multitask_cpu.yaml").read_text())
    assert bench["predictor"]["checkpoint"] == last_checkpoint(mt)
    assert bench["env"]["action_space"] == spec["env"]["action_space"]


def print_collect_config(path: str) -> dict:
    """The collection spec a ``collect --config PATH`` file resolves to (defaults filled in)."""
    from dataclasses import asdict

    import yaml

    from vf_lightning.data.collect import CollectionConfig
    from vf_lightning.envs.config import TabletopConfig

    raw = yaml.safe_load((REPO / path).read_text())
    fields = {k: v for k, v in raw.items() if k in CollectionConfig.__dataclass_fields__ and k != "env"}
    out = asdict(CollectionConfig(env=TabletopConfig(**raw["env"]), **fields))
    out["env"] = {k: list(v) if isinstance(v, tuple) else v for k, v in out["env"].items()}
    return out


def assert_collections_match(specs: list, paths: tuple[str, ...]) -> None:
    """Each data_dir's collection spec collects what its standalone ``collect --config`` file does."""
    for spec, path in zip(specs, paths, strict=True):
        standalone = print_collect_config(path)
        for key in ("env", "sampler", "num_trajectories", "trajectory_length", "trajectories_per_shard", "seed"):
            assert spec[key] == standalone[key], (path, key)


def test_more_data_finetune_continues_the_first_on_data_push_and_push_seed1():
    """configs/dna_action_maps_finetune_more_data.yaml, layered after the first fine-tune, starts
    from the first fine-tune's last.ckpt, trains on data/push plus data/push_seed1 with one
    collection spec per directory equal to configs/collect/push.yaml's and push_seed1.yaml's
    (so a fresh checkout collects exactly those), writes into its own folder and otherwise
    changes only the learning-rate schedule."""
    import yaml

    stack = [*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"]
    first = print_config(stack)
    more = print_config([*stack, "configs/dna_action_maps_finetune_more_data.yaml"])
    model = more["model"]["init_args"]
    assert model["init_checkpoint"] == last_checkpoint(first) == "outputs/dna_finetune/checkpoints/last.ckpt"
    assert model["track_weight"] == first["model"]["init_args"]["track_weight"]
    assert model["lr"] < first["model"]["init_args"]["lr"] and model["end_lr"] < model["lr"]
    data = more["data"]["init_args"]
    assert data["data_dir"] == ["data/push", "data/push_seed1"]
    assert_collections_match(data["collection"], ("configs/collect/push.yaml", "configs/collect/push_seed1.yaml"))
    assert [s["seed"] for s in data["collection"]] == [0, 1]
    assert yaml.safe_load((REPO / "configs/collect/push_seed1.yaml").read_text())["output_dir"] == "data/push_seed1"
    assert last_checkpoint(more) == "outputs/dna_finetune_more_data/checkpoints/last.ckpt"
    dirs = [cb["init_args"]["dirpath"] for cb in more["trainer"]["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs and all(d.startswith("outputs/dna_finetune_more_data/") for d in dirs)
    assert more["trainer"]["logger"]["init_args"]["save_dir"] == more["trainer"]["default_root_dir"] == "outputs/dna_finetune_more_data"
    for cfg in (first, more):
        for key in ("init_checkpoint", "lr", "end_lr"):
            cfg["model"]["init_args"].pop(key)
        for key in ("data_dir", "collection"):
            cfg["data"]["init_args"].pop(key)
        for key in ("default_root_dir", "logger", "callbacks"):
            cfg["trainer"].pop(key)
    assert first == more


def test_open_loop_finetune_continues_the_first_with_no_ground_truth_frames():
    """configs/dna_action_maps_finetune_open_loop.yaml, layered after the first fine-tune, starts
    from the first fine-tune's last.ckpt, feeds no ground-truth frame at any step (probability
    0 throughout, where the stack keeps a 0.25 floor), writes into its own folder and otherwise
    changes only the learning-rate schedule and the step count."""
    from vf_lightning.models.video_prediction import ground_truth_probability

    stack = [*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"]
    first = print_config(stack)
    ol = print_config([*stack, "configs/dna_action_maps_finetune_open_loop.yaml"])
    model = ol["model"]["init_args"]
    assert model["init_checkpoint"] == last_checkpoint(first) == "outputs/dna_finetune/checkpoints/last.ckpt"
    assert first["model"]["init_args"]["schedule_sampling_floor"] == 0.25
    for step in (0, 100, 1249):
        assert ground_truth_probability(step, model["schedule_sampling_k"], model["schedule_sampling_floor"]) == 0.0
        assert ground_truth_probability(
            step, first["model"]["init_args"]["schedule_sampling_k"], first["model"]["init_args"]["schedule_sampling_floor"]
        ) == 0.25
    assert model["track_weight"] == first["model"]["init_args"]["track_weight"]
    assert model["lr"] < first["model"]["init_args"]["lr"] and model["end_lr"] < model["lr"]
    assert last_checkpoint(ol) == "outputs/dna_finetune_open_loop/checkpoints/last.ckpt"
    dirs = [cb["init_args"]["dirpath"] for cb in ol["trainer"]["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs and all(d.startswith("outputs/dna_finetune_open_loop/") for d in dirs)
    assert ol["trainer"]["logger"]["init_args"]["save_dir"] == ol["trainer"]["default_root_dir"] == "outputs/dna_finetune_open_loop"
    for cfg in (first, ol):
        for key in ("init_checkpoint", "lr", "end_lr", "lr_decay_steps", "schedule_sampling_floor"):
            cfg["model"]["init_args"].pop(key)
        for key in ("default_root_dir", "logger", "callbacks", "max_steps", "max_time"):
            cfg["trainer"].pop(key)
    assert first == ol


def test_second_dna_finetune_starts_from_the_first_and_changes_only_the_track_weight():
    """configs/dna_action_maps_finetune2.yaml, layered after the first fine-tune, starts from
    the weights the first fine-tune saves, writes into its own folder and changes nothing but
    the track weight (0.01 -> 0.03)."""
    stack = [*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"]
    first = print_config(stack)
    second = print_config([*stack, "configs/dna_action_maps_finetune2.yaml"])
    model = second["model"]["init_args"]
    assert model["init_checkpoint"] == last_checkpoint(first) == "outputs/dna_finetune/checkpoints/last.ckpt"
    assert model["track_weight"] == 0.03 > first["model"]["init_args"]["track_weight"]
    assert last_checkpoint(second) == "outputs/dna_finetune2/checkpoints/last.ckpt"
    dirs = [cb["init_args"]["dirpath"] for cb in second["trainer"]["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs and all(d.startswith("outputs/dna_finetune2/") for d in dirs)
    assert second["trainer"]["logger"]["init_args"]["save_dir"] == second["trainer"]["default_root_dir"] == "outputs/dna_finetune2"
    for cfg in (first, second):
        for key in ("init_checkpoint", "track_weight"):
            cfg["model"]["init_args"].pop(key)
        for key in ("default_root_dir", "logger", "callbacks"):
            cfg["trainer"].pop(key)
    assert first == second


def test_push_data_finetune_continues_the_first_on_data_push_and_push_directed():
    """configs/dna_action_maps_finetune_push_data.yaml, layered after the first fine-tune, starts
    from the first fine-tune's last.ckpt, trains on data/push plus data/push_directed with
    collection specs equal to configs/collect/push.yaml's and push_directed.yaml's (the second
    with the object_push sampler), writes into its own folder and otherwise changes only the
    learning-rate schedule and the step count, which benchmarks/rebuild_push_stack.sh repeats."""
    import re

    import yaml

    stack = [*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml"]
    first = print_config(stack)
    pushes = print_config([*stack, "configs/dna_action_maps_finetune_push_data.yaml"])
    model = pushes["model"]["init_args"]
    assert model["init_checkpoint"] == last_checkpoint(first) == "outputs/dna_finetune/checkpoints/last.ckpt"
    assert model["lr"] < first["model"]["init_args"]["lr"] and model["end_lr"] < model["lr"]
    data = pushes["data"]["init_args"]
    assert data["data_dir"] == ["data/push", "data/push_directed"]
    assert_collections_match(data["collection"], ("configs/collect/push.yaml", "configs/collect/push_directed.yaml"))
    assert data["collection"][1]["sampler"]["name"] == "object_push"
    assert yaml.safe_load((REPO / "configs/collect/push_directed.yaml").read_text())["output_dir"] == "data/push_directed"
    assert last_checkpoint(pushes) == "outputs/dna_finetune_push_data/checkpoints/last.ckpt"
    dirs = [cb["init_args"]["dirpath"] for cb in pushes["trainer"]["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs and all(d.startswith("outputs/dna_finetune_push_data/") for d in dirs)
    script = REBUILD.read_text()
    stage = re.search(r"finetune_push_data\) fit finetune_push_data (\S+) (\d+) ", script)
    assert stage and stage.group(1) == last_checkpoint(pushes) and int(stage.group(2)) == pushes["trainer"]["max_steps"]
    for cfg in (first, pushes):
        for key in ("init_checkpoint", "lr", "end_lr", "lr_decay_steps"):
            cfg["model"]["init_args"].pop(key)
        for key in ("data_dir", "collection"):
            cfg["data"]["init_args"].pop(key)
        for key in ("default_root_dir", "logger", "callbacks", "max_steps", "max_time"):
            cfg["trainer"].pop(key)
    assert first == pushes


def test_floor05_control_is_the_open_loop_continuation_with_the_floor_at_half():
    """configs/dna_action_maps_finetune_floor05.yaml, layered after the open-loop config, differs
    from it only in the ground-truth floor (0 -> 0.5) and the run folder, and its
    benchmarks/rebuild_push_stack.sh stage names the same checkpoint and step count."""
    import re

    stack = [*PLANNING_STACK, "configs/dna_action_maps_scratch.yaml", "configs/dna_action_maps_finetune.yaml",
             "configs/dna_action_maps_finetune_open_loop.yaml"]
    ol = print_config(stack)
    half = print_config([*stack, "configs/dna_action_maps_finetune_floor05.yaml"])
    assert ol["model"]["init_args"]["schedule_sampling_floor"] == 0.0 and half["model"]["init_args"]["schedule_sampling_floor"] == 0.5
    assert half["model"]["init_args"]["init_checkpoint"] == "outputs/dna_finetune/checkpoints/last.ckpt"
    assert last_checkpoint(half) == "outputs/dna_finetune_tf50/checkpoints/last.ckpt"
    assert half["trainer"]["logger"]["init_args"]["save_dir"] == "outputs/dna_finetune_tf50"
    script = REBUILD.read_text()
    stage = re.search(r"finetune_floor05\) fit finetune_floor05 (\S+) (\d+) ", script)
    assert stage and stage.group(1) == last_checkpoint(half) and int(stage.group(2)) == half["trainer"]["max_steps"]
    for cfg in (ol, half):
        cfg["model"]["init_args"].pop("schedule_sampling_floor")
        for key in ("default_root_dir", "logger", "callbacks"):
            cfg["trainer"].pop(key)
    assert ol == half



def rebuild_dry_run(*args: str) -> list[list[str]]:
    """The commands ``rebuild_push_stack.sh --dry_run ARGS`` would run on a checkout with no
    checkpoints (a copy of the script in an empty folder, so that none is skipped or resumed),
    each split into its words."""
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "benchmarks").mkdir()
        script = shutil.copy(REBUILD, Path(tmp) / "benchmarks")
        run = subprocess.run(["bash", script, "--dry_run", *args], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return [line.split()[1:] for line in run.stdout.splitlines() if line.startswith("[dry_run] ")]


def test_rebuild_stage_parents_are_the_init_checkpoints_their_configs_name(planning_stacks):
    """Each fit stage of benchmarks/rebuild_push_stack.sh names the checkpoint it starts from (what
    ``--seed`` moves into the seed's folder): the init_checkpoint set by the last of its configs
    that sets one, and ``-`` for the DNA from scratch, whose resolved config starts from none."""
    import re

    import yaml

    script = REBUILD.read_text().replace("\\\n", " ")
    stages = re.findall(r"^\s+(\w+)\) fit \1 (\S+) (\d+) (\S+) \"\$\{stack\[@\]\}\"(.*?);;", script, re.M)
    assert {s[0] for s in stages} == {"dna", "finetune", "finetune2", "finetune_more_data", "finetune_push_data",
                                      "finetune_open_loop", "finetune_floor05"}
    for name, _, _, parent, rest in stages:
        named = [yaml.safe_load((REPO / c).read_text()) for c in re.findall(r"--config (\S+)", rest)]
        inits = [c["model"]["init_args"]["init_checkpoint"] for c in named
                 if "init_checkpoint" in c.get("model", {}).get("init_args", {})]
        if name == "dna":
            assert parent == "-" and not inits and planning_stacks[1]["model"]["init_args"]["init_checkpoint"] is None
        else:
            assert inits and parent == inits[-1], (name, parent, inits)


def test_rebuild_seed_moves_a_stack_into_its_own_folders_and_changes_nothing_else():
    """``rebuild_push_stack.sh --seed 3 finetune2`` fits the second fine-tune with seed_everything 3
    into outputs/seed3/dna_finetune2 (logger and every checkpoint), starting from seed 3's first
    fine-tune; the resolved config is otherwise the seed-0 one, whose command is the configs' own.
    The registration stage moves to runs/seed3/registration."""
    (seeded,) = rebuild_dry_run("--seed", "3", "finetune2")
    (plain,) = rebuild_dry_run("finetune2")
    assert seeded[:4] == plain[:4] == ["python", "-m", "vf_lightning", "fit"]
    assert "--seed_everything" not in plain and "--trainer.default_root_dir" not in plain

    def resolved(cmd: list[str]) -> dict:
        configs = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--config"]
        extra = [a for i, a in enumerate(cmd[4:], 4) if a != "--config" and cmd[i - 1] != "--config"]
        return print_config(configs, extra=tuple(extra))

    a, b = resolved(plain), resolved(seeded)
    assert a["seed_everything"] == 0 and b["seed_everything"] == 3
    assert b["trainer"]["default_root_dir"] == b["trainer"]["logger"]["init_args"]["save_dir"] == "outputs/seed3/dna_finetune2"
    assert last_checkpoint(b) == "outputs/seed3/dna_finetune2/checkpoints/last.ckpt"
    dirs = [cb["init_args"]["dirpath"] for cb in b["trainer"]["callbacks"] if "dirpath" in cb.get("init_args", {})]
    assert dirs and all(d == "outputs/seed3/dna_finetune2/checkpoints" for d in dirs)
    assert a["model"]["init_args"]["init_checkpoint"] == "outputs/dna_finetune/checkpoints/last.ckpt"
    assert b["model"]["init_args"]["init_checkpoint"] == "outputs/seed3/dna_finetune/checkpoints/last.ckpt"
    for cfg in (a, b):
        cfg.pop("seed_everything")
        cfg["model"]["init_args"].pop("init_checkpoint")
        for key in ("default_root_dir", "logger", "callbacks"):
            cfg["trainer"].pop(key)
    assert a == b
    (registration,) = rebuild_dry_run("--seed", "3", "registration")
    assert registration[4:] == ["--config", "configs/registration.yaml", "--seed_everything", "3",
                                "--trainer.default_root_dir", "runs/seed3/registration"]


def test_rebuild_refuses_a_bad_seed_an_unknown_option_and_a_missing_parent():
    """Bad arguments are named before anything trains, and a fine-tune whose parent checkpoint is
    missing stops with the path it needs (exit 2, no fit started)."""
    for args, message in ((["--seed", "x", "dna"], "--seed needs a non-negative integer, got 'x'"),
                          (["--seed"], "--seed needs a non-negative integer, got ''"),
                          (["--sed", "1"], "unknown option '--sed'; expected --seed N or --dry_run"),
                          (["--seed", "987654", "finetune2"],
                           "finetune2 starts from outputs/seed987654/dna_finetune/checkpoints/last.ckpt, which does not exist")):
        run = subprocess.run(["bash", str(REBUILD), *args], capture_output=True, text=True, timeout=120)
        assert run.returncode == 2 and message in run.stderr, (args, run.stderr)
        assert "fit --config" not in run.stdout


def test_rebuild_resumes_without_the_time_cap_and_stops_when_a_fit_ends_short(tmp_path):
    """A stage with a checkpoint resumes it with ``--trainer.max_time null`` (the timer resumes
    with the time already spent, suspended time included). A fit that stops before the stage's
    steps, as one capped by max_time does (exit 0), stops the script (exit 3, naming the step)
    instead of starting the next stage from it. The fit here is a stand-in ``python`` on PATH
    that does nothing for ``-m vf_lightning fit`` and runs the real interpreter otherwise (the
    script reads checkpoints' steps with it)."""
    import shutil

    (tmp_path / "benchmarks").mkdir()
    script = shutil.copy(REBUILD, tmp_path / "benchmarks")
    ckpt = tmp_path / "outputs" / "dna_action_maps" / "checkpoints" / "last.ckpt"
    ckpt.parent.mkdir(parents=True)
    torch.save({"global_step": 1000}, ckpt)
    dry = subprocess.run(["bash", script, "--dry_run", "dna"], capture_output=True, text=True, timeout=120)
    assert dry.returncode == 0, dry.stderr
    (line,) = [x for x in dry.stdout.splitlines() if x.startswith("[dry_run] ")]
    assert line.endswith("--ckpt_path last --trainer.max_time null")
    shim = tmp_path / "bin"
    shim.mkdir()
    (shim / "python").write_text(
        f'#!/usr/bin/env bash\nif [ "$1 $2 $3" = "-m vf_lightning fit" ]; then echo "fit $*" >> {tmp_path}/fits; exit 0; fi\n'
        f'exec {sys.executable} "$@"\n'
    )
    (shim / "python").chmod(0o755)
    env = dict(os.environ, PATH=f"{shim}:{os.environ['PATH']}")
    run = subprocess.run(["bash", script, "dna", "finetune"], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 3, (run.stdout, run.stderr)
    assert "dna stopped before step 2600 (step 1000 in outputs/dna_action_maps/checkpoints/last.ckpt" in run.stderr
    assert len((tmp_path / "fits").read_text().splitlines()) == 1  # the fine-tune never started
    assert "finetune:" not in run.stdout


def test_rebuild_keeps_a_complete_play_data_set_and_collects_a_missing_one(tmp_path):
    """The collect stage collects data/push where there is none, and keeps a complete one
    (whose spec may predate the configs', as this machine's does), saying so."""
    import shutil

    from test_data_store import write_dataset

    (tmp_path / "benchmarks").mkdir()
    script = shutil.copy(REBUILD, tmp_path / "benchmarks")
    fresh = subprocess.run(["bash", script, "--dry_run", "collect"], capture_output=True, text=True, timeout=120)
    assert fresh.returncode == 0, fresh.stderr
    assert "[dry_run] python -m vf_lightning collect --config configs/collect/push.yaml --workers 2" in fresh.stdout
    write_dataset(tmp_path / "data" / "push", num_trajectories=2, per_shard=2, length=4, size=16)
    kept = subprocess.run(["bash", script, "--dry_run", "collect"], capture_output=True, text=True, timeout=120)
    assert kept.returncode == 0, kept.stderr
    assert "[rebuild] collect: data/push holds a complete data set, skipped" in kept.stdout
    assert "[dry_run]" not in kept.stdout
