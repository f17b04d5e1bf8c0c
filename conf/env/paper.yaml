# The paper / Extreme Parkour setting: 6144 envs on the 10 x 40 grid (EP legged_robot_config.py: env, terrain, commands).
# Every key except `name` is a ParkourEnv keyword argument:
#   ParkourEnv(**cfg_without_name, device=..., seed=...)
name: paper
num_envs: 6144
terrain:
  num_rows: 10
  num_cols: 40
  types: [pads, hurdle, flat, step, gap]   # the paper's five types, 0.2 each (EP legged_robot_config.py, terrain_dict)
  weights: [0.2, 0.2, 0.2, 0.2, 0.2]
  tile_length: 18.0
  tile_width: 4.0
  horizontal_scale: 0.05
  # EP's roughness (terrain.py, Terrain.add_roughness): every tile, obstacles included, gets noise of
  # +-h, h ~ u[0.02, 0.06] m, at a 7.5 cm scale. Each tile and its ring is then one MuJoCo height field
  # (~113 MB for the 400, shared by all simulations), at ~1.5x the physics of the smooth box pools:
  # 23-27 against 16.5-17 us CPU per simulation substep (python -m parkour_torchrl.terrain.benchmark,
  # 2026-12-15 09:05 UTC; parkour_torchrl/terrain/grid.py).
  roughness: [0.02, 0.06]
  seed: 0
rewards: {}            # paper Table III
clip_reward_at_zero: true
randomization:
  friction: [0.6, 2.0]
  com_offset: [-0.2, 0.2]
  added_mass: [0.0, 3.0]
  kp_strength: [0.8, 1.2]
  kd_strength: [0.8, 1.2]
  command_vel: [0.3, 0.8]
  push_interval_s: 8.0
  push_vel_xy: 0.5
curriculum:
  max_init_level: 5
  promote_distance_ratio: 0.8
  demote_distance_ratio: 0.4
episode_length_s: 20.0
action_delay: false    # the initial setting; the recipe switches it on at algo.action_delay_from_iteration
reset_joint_noise: [0.0, 0.9]        # EP _reset_dofs: default + u[0, 0.9] rad, clipped to the joint ranges
random_initial_episode_length: true  # rsl_rl init_at_random_ep_len: time-outs not in lockstep
command_resample_s: 6.0              # EP commands.resampling_time
obs_refresh_steps: 5
goal_reach_radius: 0.2
goal_reach_delay_s: 0.1
max_roll: 1.5
max_pitch: 1.5
min_base_height: -0.25
spawn_xy_range: 0.0
spawn_yaw_range: 0.0
num_threads: 0
torch_threads: 1
compile_step_math: false   # torch.compile of the step math, meant for the GPU; off until scripts/gpu_check.sh has measured it there
backend: mujoco_warp   # mujoco-warp: on device=cuda the paper's 6144 envs (on the CPU it runs, slowly)
