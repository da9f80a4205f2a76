# Relative arrangements of an object pair (paper §4.3, Table 3): "push A to the <direction>
# of B", any absolute position counts. Rows compare goal specifications on the same tasks.
# The classifier row uses the CAML cost (vf_lightning.planning.classifier_cost) with the task's
# positive examples (Goal.goal_examples) and a CAML checkpoint (fit --config configs/caml.yaml).
# The DSAE row uses the latent feature-point distance (vf_lightning.planning.latent_cost) to the
# same example; point its checkpoint at a trained DSAEModule.
#   python -m vf_lightning evaluate --config configs/benchmark/relative.yaml
suite:
  name: relative
  families:
    - name: relative
      num_tasks: 24
  seed: 3000
  max_steps: 60
env:
  num_objects: 2
  image_height: 48
  image_width: 64
  cameras: [front]
  action_space: xy
predictor:
  checkpoint: outputs/sna/checkpoints/last.ckpt
  device: cpu
  precision: auto            # bf16 autocast where native (~1.7x on AMX CPUs), else fp32 ("32", "bf16")
  conv_backend: auto         # fp32 on CPU: oneDNN off (1.2x on AVX2); bf16: oneDNN ("onednn", "native")
planner:
  horizon: 13
  replan_every: 1
  warm_start: true
  optimizer:
    name: cem
    num_samples: 200
    num_iterations: 3
    num_elites: 10
    action_repeat: 3
    initial_std: [0.05, 0.05]
    action_low: [-0.05, -0.05]
    action_high: [0.05, 0.05]
  sampler:
    name: gaussian
    std: [0.05, 0.05]
    action_repeat: 3
    low: [-0.05, -0.05]
    high: [0.05, 0.05]
rows:
  - name: classifier
    cost: {name: classifier, checkpoint: outputs/caml/checkpoints/last.ckpt, num_steps: 1}   # adapt as in meta-training
  - name: dsae_latent_distance
    cost:
      class_path: vf_lightning.planning.latent_cost.LatentDistanceCost
      init_args: {checkpoint: outputs/dsae/checkpoints/last.ckpt}
  - name: pixel_error
    cost: {name: image_mse, reference: nearest_example}   # the nearest of the five examples
output_dir: outputs/benchmark/relative
num_gifs: 3
num_threads: 1
