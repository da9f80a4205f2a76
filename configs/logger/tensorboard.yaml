# TensorBoard logger (the default of configs/sna.yaml). Use with any fit config:
#   python -m vf_lightning fit --config configs/sna.yaml --trainer.logger configs/logger/tensorboard.yaml
# Videos need `pip install moviepy`; without it PredictionVideoLogger logs a film strip image.
class_path: lightning.pytorch.loggers.TensorBoardLogger
init_args:
  save_dir: outputs
  name: tensorboard
  default_hp_metric: false
