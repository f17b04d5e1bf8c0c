# The embedded small CPU default (the quick start): enough envs on an easy, small grid for a
# PPO run of minutes on 2 cores. Its departures from EP (and the algo/small.yaml ones) were
# chosen by the deterministic evaluation of the trained policy, measured in
# docs/cpu_training.md; env=paper (paper.yaml) puts EP's values back.
# Every key except `name` is a ParkourEnv keyword argument:
#   ParkourEnv(**cfg_without_name, device=..., seed=...)
name: small
num_envs: 256          # EP 6144; 256 x 24 steps a batch: with 2 epochs the update costs what the collection does (docs/cpu_training.md)
terrain:
  num_rows: 4          # easy levels only: difficulty row/3
  num_cols: 6          # one column per type
  types: [box, step, gap, hurdle, pads, flat]
  weights: [0.1, 0.1, 0.2, 0.2, 0.2, 0.2]
  tile_length: 18.0
  tile_width: 4.0
  horizontal_scale: 0.05
  roughness: 0.0       # smooth, for the short CPU run: EP's roughness (paper.yaml) costs ~1.5x its physics (23-27 vs 16.5-17 us CPU per sim-substep, terrain benchmark 2026-12-15)
  seed: 0
rewards:               # paper Table III coefficients except these; override per term, null drops one
  # With EP's weights 98% of the first batch's steps (std 1.0) and 81% at std 0.5 have a
  # total below 0, clipped to 0: no signal. A quarter of EP's smoothness penalties and
  # twice its tracking weight leave the run a reward to climb (docs/cpu_training.md).
  tracking_goal_vel: 3.0    # EP 1.5
  ang_vel_xy: -0.0125       # EP -0.05
  dof_acc: -6.25e-8         # EP -2.5e-7
  action_rate: -0.025       # EP -0.1
terminations: {}       # EP's episode ends (parkour_torchrl/envs/terminations.py); null drops one: +env.terminations.time_out=null
clip_reward_at_zero: true
termination_penalty: -3.0  # EP 0: with the reward clipped at 0 a fall cost nothing; over 4 seeds with the 0.4 m goal radius -3 fell in 17% of the episodes against -2's 26% (docs/cpu_training.md, rounds 3-6; -5 stood still)
randomization:
  friction: [0.6, 2.0]
  com_offset: [-0.05, 0.05]   # narrower than the paper's +-0.2 m for the short run
  added_mass: [0.0, 3.0]
  kp_strength: [0.8, 1.2]
  kd_strength: [0.8, 1.2]
  command_vel: [0.3, 0.8]
  push_interval_s: 8.0
  push_vel_xy: 0.5
curriculum:
  max_init_level: 0    # everyone starts on the easiest row: any level above 0 was earned
  promote_distance_ratio: 0.8
  demote_distance_ratio: 0.4
episode_length_s: 10.0   # paper 20 s; shorter episodes give a short CPU run more curriculum updates
action_delay: false    # the initial setting; the recipe switches it on at algo.action_delay_from_iteration
reset_joint_noise: [0.0, 0.9]        # EP _reset_dofs: default + u[0, 0.9] rad, clipped to the joint ranges
random_initial_episode_length: true  # rsl_rl init_at_random_ep_len: time-outs not in lockstep
command_resample_s: 6.0              # EP commands.resampling_time
obs_refresh_steps: 5
goal_reach_radius: 0.4   # EP 0.2: a robot that passes a goal 0.2-0.4 m off turns back to it, and those U-turns were most falls on flat tiles (docs/cpu_training.md, round 5)
goal_reach_delay_s: 0.1
feet_edge_min_difficulty: 0.4444444444444444  # EP: its terrain_levels > 3 of 10 rows (rows 2-3 here)
max_roll: 1.5
max_pitch: 1.5
min_base_height: -0.25
spawn_xy_range: 0.0
spawn_yaw_range: 0.0
num_threads: 0
torch_threads: 1
compile_step_math: false   # torch.compile of the step math: ~0.8 ms of a 30 ms step here, 10-25 s to compile (2026-12-17)
backend: mujoco_batch
