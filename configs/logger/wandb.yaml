# Weights & Biases logger:
#   python -m vf_lightning fit --config configs/sna.yaml --trainer.logger configs/logger/wandb.yaml
# Offline by default (no account or network needed); `wandb sync outputs/wandb/...` later, or
# set offline: false after `wandb login`. Prediction videos are logged as GIF wandb.Video.
class_path: lightning.pytorch.loggers.WandbLogger
init_args:
  project: vf_lightning
  name: null                # wandb picks a run name (not the TensorBoard default it replaces)
  save_dir: outputs
  offline: true
  log_model: false
