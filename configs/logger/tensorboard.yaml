# TensorBoard logger (the default of configs/sna.yaml). Use with any fit config:
#   python -m vf_lightning fit --config configs/sna.yaml --trainer.logger configs/logger/tensorboard.yaml
# Videos need moviepy 1.x (`pip install -e ".[media]"`; moviepy 2 has no moviepy.editor, which
# TensorBoard's add_video imports); without it the videos are logged as film strip images.
class_path: lightning.pytorch.loggers.TensorBoardLogger
init_args:
  save_dir: outputs
  name: tensorboard
  default_hp_metric: false
