# The paper / Extreme Parkour setting: 6144 envs on the 10 x 40 grid (EP legged_robot_config.py: env, terrain, commands),
# as ParkourEnvConfig.paper() (tests/envs/test_configs.py holds the two equal).
# It is small.yaml with what differs below: every other key keeps small's value (or, where small.yaml
# sets none, ParkourEnvConfig's default).
# Every key except `name` is a ParkourEnv keyword argument:
#   ParkourEnv(**cfg_without_name, device=..., seed=...)
defaults:
  - small
  - _self_

name: paper
num_envs: 6144
terrain:
  num_rows: 10
  num_cols: 40
  types: [pads, hurdle, flat, step, gap]   # the paper's five types, 0.2 each (EP legged_robot_config.py, terrain_dict)
  weights: [0.2, 0.2, 0.2, 0.2, 0.2]
  # EP's roughness (terrain.py, Terrain.add_roughness): every tile, obstacles included, gets noise of
  # +-h, h ~ u[0.02, 0.06] m, at a 7.5 cm scale. Each tile and its ring is then one MuJoCo height field
  # (~113 MB for the 400, shared by all simulations), at ~1.5x the physics of the smooth box pools:
  # 23-27 against 16.5-17 us CPU per simulation substep (python -m parkour_torchrl.benchmarks.terrain,
  # 2026-12-15 09:05 UTC; parkour_torchrl/terrain/grid.py).
  roughness: [0.02, 0.06]
randomization:
  com_offset: [-0.2, 0.2]   # paper Table II
curriculum:
  max_init_level: 5
episode_length_s: 20.0
rewards:                 # paper Table III, where small.yaml departs from it
  tracking_goal_vel: 1.5
  ang_vel_xy: -0.05
  dof_acc: -2.5e-7
  action_rate: -0.1
  feet_edge: -1.0
termination_penalty: 0.0
goal_reach_radius: 0.2    # EP next_goal_threshold
backend: mujoco_warp   # mujoco-warp: on device=cuda the paper's 6144 envs (on the CPU it runs, slowly)
