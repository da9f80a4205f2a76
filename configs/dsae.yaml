# The deep spatial autoencoder (Finn et al. 2016) of the relative-arrangement comparison
# (paper §VII-C: "an autoencoder (DSAE) trained on the same data used for our classifier").
#
#   OMP_NUM_THREADS=1 python -m vf_lightning fit --config configs/dsae.yaml
#
# Same images as configs/caml.yaml (data/relative, rendered on first use; the two configs
# share the data settings so the files are reused), every support and query image of a
# meta-batch is a reconstruction example. The relative suite's dsae_latent_distance row
# (configs/benchmark/relative*.yaml) reads outputs/dsae/checkpoints/last.ckpt
# through vf_lightning.planning.latent_cost.LatentDistanceCost.
seed_everything: 0
model:
  class_path: vf_lightning.models.dsae.DSAEModule
  init_args:
    conv_channels: [64, 32, 16]     # orig DSAE: 64, 32, 16 (16 feature points)
    kernel_sizes: [7, 5, 5]         # orig
    reconstruction_size: [12, 16]   # grayscale target, 48x64 / 4
    temperature: 0.1
    learning_rate: 0.001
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
    meta_batch_size: 8
    support_size: 5
    query_positives: 5
    query_negatives: 5
    tasks_per_epoch: 400            # 50 batches of 8 x 15 = 120 images per epoch
    num_workers: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 8                     # 400 batches
  check_val_every_n_epoch: 2
  log_every_n_steps: 10
  enable_progress_bar: false
  default_root_dir: outputs/dsae  # the run's one folder: the logger and the checkpoints below follow it
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: ${trainer.default_root_dir}
      name: tensorboard
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: ${trainer.default_root_dir}/checkpoints
        monitor: val/reconstruction
        mode: min
        save_last: true
        filename: dsae-{epoch}-{step}
