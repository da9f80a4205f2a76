# Grasp-capable tabletop (lift/place tasks, grasp-reflex play data): dx, dy, dz, dyaw, grasp.
num_objects: 2
action_space: xyz_yaw_grasp
cameras: [front, side]
