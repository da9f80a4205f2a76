# Cloth folding: a 9x9 flexcomp sheet (20 cm), no blocks, grasp-capable gripper.
num_objects: 0
cloth: true
cloth_count: 9
cloth_spacing: 0.025
action_space: xyz_yaw_grasp
cameras: [front, side]
