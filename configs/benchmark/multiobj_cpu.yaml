# Multi-objective pushing (paper Table 1) sized for a 2-core CPU: the suite of multiobj.yaml
# (move one object to its goal, keep the other where it is) with push_cpu.yaml's planner:
# max_steps 45 (multiobj.yaml 60), replan every 3 steps, iCEM with M = 50 decaying to 12
# (multiobj.yaml: the paper's CEM, M = 200, every step). The push play data has two objects
# and both cameras (configs/collect/push.yaml), so a predictor trained by the default configs
# plans in its own training scene here. Results: benchmarks/planning_results.md.
#   python -m vf_lightning evaluate --config configs/benchmark/multiobj_cpu.yaml --tasks 0:20 \
#       --only '[random, simulator_oracle, sna, dna]' --jobs 2
# (the dna row reads its own checkpoint below: train it with configs/dna_action_maps_scratch.yaml)
suite:
  name: multiobj
  families:
    - name: multiobj
      num_tasks: 20
  seed: 2000
  max_steps: 45
env:
  num_objects: 2
  image_height: 48
  image_width: 64
  cameras: [front, side]
  action_space: xy
predictor:
  # The sna row's predictor: the SNA planning stack (configs/sna_action_maps_scratch.yaml
  # layered last), trained like the dna row's below.
  checkpoint: outputs/sna_action_maps/checkpoints/last.ckpt
  device: cpu
  precision: auto
  conv_backend: auto
  chunk_size: null
planner:
  horizon: 13
  replan_every: 3
  warm_start: true
  pixel_sigma: 0.0
  optimizer:
    name: icem
    num_samples: 50
    num_iterations: 3
    num_elites: 5
    population_decay: 2.0
    action_repeat: 3
    initial_std: [0.05, 0.05]
    warm_start_std_factor: 0.5
    action_low: [-0.05, -0.05]
    action_high: [0.05, 0.05]
    inadmissible: resample
  sampler:
    name: gaussian
    std: [0.05, 0.05]
    action_repeat: 3
    low: [-0.05, -0.05]
    high: [0.05, 0.05]
rows:
  - name: random
    mode: random
  - name: sna
    tracker: predictor
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: dna
    # The planning SNA stack with variant dna (configs/dna_action_maps_scratch.yaml, layered
    # last): same data, schedule and 2600 steps as the SNA row's predictor.
    checkpoint: outputs/dna_action_maps/checkpoints/last.ckpt
    tracker: predictor
    cost: {name: pixel_distance, final_step_weight: 10.0}
  - name: simulator_oracle
    model: simulator
    tracker: ground_truth
    cost: {name: pixel_distance, final_step_weight: 10.0}
output_dir: outputs/benchmark/multiobj_cpu
num_gifs: 2
num_threads: 1
loggers:
  - class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args: {save_dir: outputs/benchmark/multiobj_cpu, name: tensorboard}
