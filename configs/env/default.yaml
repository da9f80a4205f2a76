# Every TabletopConfig field (vf_lightning/envs/config.py) at its default. Units: m, rad, s;
# the table top is z = 0 and the gripper's z is its fingertip height above it.
# Use as the `env:` section of a collect/benchmark config, or
#   TabletopConfig(**yaml.safe_load(open("configs/env/default.yaml")))
num_objects: 1            # L-blocks, 0-4 (0 only with cloth)
num_distractors: 0        # cylinders no task refers to, 0-4
object_split: train       # train | heldout (disjoint block sizes and colours)
object_scale: 1.5         # block arm lengths and width x this (1.0: the first, 2-3 px wide blocks)
object_two_tone: true     # short arm in a darker shade (false: one flat colour)
cloth: false              # add a flexcomp cloth sheet
cloth_count: 9            # cloth vertices per side
cloth_spacing: 0.025      # distance between cloth vertices
image_height: 48
image_width: 64
cameras: [front, side]    # V axis of images; also available: top
action_space: xy          # xy (push) | xyz | xyz_yaw_grasp
max_delta_xy: 0.05        # |dx|, |dy| bound per step
max_delta_z: 0.05
max_delta_yaw: 0.3926990817   # pi / 8
clip_actions: true        # clip finite out-of-bound actions (false: raise)
physics_timestep: 0.005
substeps: 10              # physics steps per action (targets interpolated over them)
settle_steps: 40          # control periods simulated after placement at reset (orig)
workspace_low: [-0.25, -0.25, 0.002]
workspace_high: [0.25, 0.25, 0.2]
yaw_range: 1.5707963268   # |yaw target| bound
push_height: 0.01         # fingertip height in the xy action space
start_height: 0.12        # fingertip height at reset in the xyz* action spaces
object_margin: 0.05       # objects start this far inside the x/y workspace
min_spacing: 0.12         # minimum distance between object centres at reset
near_object_start: 0.0    # probability an episode starts with the gripper next to a block (play data with contact)
near_object_gap: [0.03, 0.08]  # gripper centre to the block's outline at such a start (m)
placement_gap: 0.005      # smallest gap (m) between footprints (L outlines, distractor discs, closed fingers) at reset; null: centre spacing only (before session 46)
finger_force: 15.0        # squeeze force per finger (N)
object_density: 400.0     # kg/m^3
arena_width: null         # goal-displacement scale; null = workspace x extent (0.5)
time_limit: .inf          # episode length (s); inf = the caller decides
camera_placements: {}     # replace a camera, e.g. {front: {position: [0, -0.5, 0.56], target: [0, 0, 0], fovy: 40}}
headlight_ambient: 0.45   # grey level of the even (ambient) light, 0-1
headlight_diffuse: 0.5    # grey level of the light from the camera, 0-1
light_diffuse: 0.35       # grey level of the directional overhead light, 0-1
table_friction: [0.6, 0.005, 0.0001]    # MuJoCo (sliding, torsional, rolling); a contact takes the larger of two geoms'
object_friction: [0.6, 0.005, 0.0001]   # blocks and distractors
finger_friction: [1.0, 0.03, 0.0001]    # gripper fingers
cloth_friction: [1.5, 0.02, 0.0001]     # the cloth sheet
