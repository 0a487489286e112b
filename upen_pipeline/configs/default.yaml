# Defaults of the paper and the authors' code (the global map sized to each building: the paper's 768 x 768
# cells hold 38.4 m, less than many floors). Every other config includes this.
seed: 0
sensor: {width: 256, height: 256, hfov_deg: 90.0, camera_height: 1.25, min_depth: 0.0, max_depth: 10.0}
robot: {forward_step: 0.25, turn_deg: 10.0, radius: 0.18}
mapping: {resolution: 0.05, global_shape: auto, crop_shape: [160, 160],
          proj_min_depth: 0.5, proj_max_depth: 3.0, obstacle_height: 0.25, ceiling_cut: 2.25}
predictor: {members: 4}
planner: {name: RRT, step_cells: 5, goal_bias: 0.2, candidates: 10}
policy: {method: upen, replan_every_explore: 30, replan_every_pointnav: 20, a1: 0.1, a2: 0.5}
