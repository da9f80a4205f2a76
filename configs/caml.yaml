# Meta-training of the CAML few-shot goal classifier (paper §V-C, DESIGN.md §6).
#
#   OMP_NUM_THREADS=1 python -m vf_lightning fit --config configs/caml.yaml
#
# Sized for the shared 2-core CPU: the first run renders the relative-arrangement data set
# (40 training pairs with training objects + 6 validation pairs with held-out objects,
# 12 images per pair and direction, ~10 s) into data/relative/, then meta-trains for 300
# steps of 8 tasks: 0.74 s per step single-threaded at load ~3, 2-3.3 s at load ~8
# (benchmarks/bench_caml.py on the shared 2-core CPU), i.e. ~4-17 min plus 3 validations
# of 10-40 s.
# OMP_NUM_THREADS=1 matters: with 2 threads on the loaded machine a step took 40-60 s.
# Checkpoints (best val/acc_after, i.e. after the 1-step adaptation used in training, and
# last) go to lightning_logs/caml/version_*/checkpoints/; ClassifierCost loads them with
# `checkpoint: <path>` (set its num_steps: 1 to adapt as in training).
seed_everything: 0
model:
  class_path: vf_lightning.models.caml_module.CAMLModule
  init_args:
    conv_channels: [32, 32, 32]   # paper: 3 conv layers of 32 channels, 3x3
    kernel_size: 3
    strides: [2, 2, 1]            # 48x64 -> 12x16 feature maps (CPU budget)
    fc_widths: [64]               # + the logit layer = 2 FC layers
    temperature: 0.1              # initial spatial-softmax temperature (1.0 stalls at chance)
    zero_init_output: true        # zero logit layer: the inner step becomes a learned similarity
    inner_lr: 1.0                 # orig ~1.0
    train_inner_steps: 1          # orig: 1 step in meta-training
    test_inner_steps: 10          # orig: up to 10 at test time (logged in validation)
    inner_reduction: mean         # MAML-code convention; the paper's literal sum overshoots at lr 1
    first_order: false
    learn_inner_lr: true          # per-tensor step sizes, init 1.0 (not in the paper; faster)
    learning_rate: 0.01           # Adam; orig 1e-3, raised to fit the 400-step CPU budget
data:
  class_path: vf_lightning.data.relative.RelativeTasksDataModule
  init_args:
    data_dir: data/relative
    train_pairs: 40
    val_pairs: 6
    val_object_split: heldout
    images_per_direction: 12
    cameras: [front]
    view: front
    image_height: 48
    image_width: 64
    distractor_fraction: 0.3333333333333333
    meta_batch_size: 8            # orig: 8 tasks per meta-batch
    support_size: 5               # K = 5 positives
    query_positives: 5
    query_negatives: 5
    tasks_per_epoch: 400          # 50 meta-steps per epoch
    num_workers: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 6
  inference_mode: false           # validation adapts with gradients
  check_val_every_n_epoch: 2
  log_every_n_steps: 10
  enable_progress_bar: false
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: lightning_logs
      name: caml
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/acc_after
        mode: max
        save_last: true
        filename: caml-{epoch}-{step}
