# Sampling ranges of random environments (docs/data.md, the paper's defaults).
num_obstacles: [1, 10]
obstacle_radius: [0.1, 1.0]    # m
obstacle_center: [-5.0, 5.0]   # m, for x and y alike
dbar_xy: [0.0, 1.0]            # m/s
dbar_theta: [0.0, 2.0]         # rad/s
robot_radius: 0.3              # m
