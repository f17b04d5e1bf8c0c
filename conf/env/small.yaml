# The embedded small CPU default: enough envs on an easy, small grid for a PPO run of
# minutes on 2 cores that learns to move forward, not to walk. Measured 2026-12-15, the
# deterministic MoE policy in 10 s episodes on this grid: after the default 100
# iterations it lurches 1.05 m and falls in 94% of the episodes (2026-12-17's code:
# 1.57 m, 66%); after 300 it moves
# 2.12 m and falls in 35% (zero actions: -0.04 m, 1%). See the README's Results.
# Every key except `name` is a ParkourEnv keyword argument:
#   ParkourEnv(**cfg_without_name, device=..., seed=...)
name: small
num_envs: 128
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
rewards: {}            # paper Table III coefficients; override per term, null drops one
terminations: {}       # EP's episode ends (parkour_torchrl/envs/terminations.py); null drops one: +env.terminations.time_out=null
clip_reward_at_zero: true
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
goal_reach_radius: 0.2
goal_reach_delay_s: 0.1
max_roll: 1.5
max_pitch: 1.5
min_base_height: -0.25
spawn_xy_range: 0.0
spawn_yaw_range: 0.0
num_threads: 0
torch_threads: 1
compile_step_math: false   # torch.compile of the step math: ~0.8 ms of a 30 ms step here, 10-25 s to compile (2026-12-17)
backend: mujoco_batch
