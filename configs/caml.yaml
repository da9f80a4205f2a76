# Meta-training of the CAML few-shot goal classifier (paper §V-C, DESIGN.md §6).
#
#   OMP_NUM_THREADS=1 python -m vf_lightning fit --config configs/caml.yaml
#
# Sized for the shared 2-core CPU: the first run renders the relative-arrangement data set
# (160 training pairs with training objects + 12 validation pairs with held-out objects,
# 12 images per pair and direction, ~1 min) into data/relative/, then meta-trains for 3000
# steps of 8 tasks (about 0.1 s per step on one thread with only the FC layers adapted,
# ~6-8 min in all with validations, beside another 1-thread job).
# Two changes from the paper's CAML, both measured on the held-out pairs (docs/DESIGN.md,
# "CAML", session 23): a distance logit layer (head: distance) and an inner loop over the FC
# layers only (inner_parameters: fc). With the paper's linear head and all layers adapted,
# held-out accuracy stayed at 0.55 (AUC 0.59) after 300-850 steps; this config: 0.88 (AUC
# 0.93) on the 96 held-out tasks, 0.75 (AUC 0.81) for the same run without the far
# negatives (python benchmarks/bench_caml.py --checkpoint outputs/caml/checkpoints/last.ckpt).
# OMP_NUM_THREADS=1 matters: with 2 threads on the loaded machine a step took 40-60 s.
# Checkpoints (best val/acc_after, i.e. after the 1-step adaptation used in training, and
# last) go to outputs/caml/checkpoints/; ClassifierCost loads them with
# `checkpoint: <path>` (set its num_steps: 1 to adapt as in training). TensorBoard logs:
# outputs/caml/tensorboard/ (before session 48: lightning_logs/caml/).
seed_everything: 0
model:
  class_path: vf_lightning.models.caml_module.CAMLModule
  init_args:
    conv_channels: [32, 32, 32]   # paper: 3 conv layers of 32 channels, 3x3
    kernel_size: 3
    strides: [2, 2, 1]            # 48x64 -> 12x16 feature maps (CPU budget)
    fc_widths: [64]               # + the logit layer = 2 FC layers
    temperature: 0.1              # initial spatial-softmax temperature (1.0 stalls at chance)
    zero_init_output: true        # linear head only: zero logit layer, the inner step is a learned similarity
    head: distance                # logit = b - (s/2) * sum (h - c)^2; the inner step pulls c to the examples (paper: linear)
    inner_lr: 1.0                 # orig ~1.0
    train_inner_steps: 1          # orig: 1 step in meta-training
    test_inner_steps: 10          # orig: up to 10 at test time (logged in validation)
    inner_reduction: mean         # MAML-code convention; the paper's literal sum overshoots at lr 1
    first_order: false
    learn_inner_lr: true          # per-tensor step sizes, init 1.0 (not in the paper; faster)
    inner_parameters: fc          # adapt the FC layers only (ANIL); the convs are meta-learned features (paper: all)
    learning_rate: 0.01           # Adam; orig 1e-3, raised for a CPU budget (chosen at 400 steps; the run is longer now)
data:
  class_path: vf_lightning.data.relative.RelativeTasksDataModule
  init_args:
    data_dir: data/relative
    train_pairs: 160
    val_pairs: 12
    val_object_split: heldout
    images_per_direction: 12
    cameras: [front]
    scene: null                   # or the suite env's camera_placements / headlight_ambient / headlight_diffuse / light_diffuse
    view: front
    image_height: 48
    image_width: 64
    distractor_fraction: 0.3333333333333333
    far_per_pair: 24              # + 24 images per pair 0.25-0.45 m apart: negatives of every task (session 23)
    meta_batch_size: 8            # orig: 8 tasks per meta-batch
    support_size: 5               # K = 5 positives
    query_positives: 5
    query_negatives: 5
    tasks_per_epoch: 400          # 50 meta-steps per epoch
    num_workers: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 60                  # 3000 meta-steps
  inference_mode: false           # validation adapts with gradients
  check_val_every_n_epoch: 10
  log_every_n_steps: 10
  enable_progress_bar: false
  default_root_dir: outputs/caml  # the run's one folder: the logger and the checkpoints below follow it
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: ${trainer.default_root_dir}
      name: tensorboard
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        monitor: val/acc_after
        mode: max
        save_last: true
        filename: caml-{epoch}-{step}
