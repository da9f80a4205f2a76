# Layered on configs/registration.yaml: the same network and loss, with half of the training
# pairs' second frames turned in the image plane by up to 30 degrees about a random pixel, so
# that the correlation features match a block that a push has turned away from its start yaw
# (the tracker's references show the start yaw; play pairs h <= 8 steps apart hardly turn).
# 30 degrees keeps the turn's displacement inside the search (max_displacement 12 px) within
# about 23 px of the turn's centre.
#   python -m vf_lightning fit --config configs/registration.yaml --config configs/registration_turned.yaml
# Session 44's training and its replays: benchmarks/registration_results.md.
model:
  init_args:
    rotation_deg: 30.0
    rotation_probability: 0.5
trainer:
  default_root_dir: runs/registration_turned
