# The embedded small CPU default (the quick start): enough envs on an easy, small grid for a
# PPO run of minutes on 2 cores. Its departures from EP (and the algo/small.yaml ones) were
# chosen by the deterministic evaluation of the trained policy, measured in
# docs/cpu_training.md; env=paper (paper.yaml) puts EP's values back.
# Every key except `name` is a ParkourEnv keyword argument:
#   ParkourEnv(**cfg_without_name, device=..., seed=...)
# This file lists what differs from ParkourEnvConfig's defaults (base_parkour_env:
# parkour_torchrl/configs.py), where each field is described (--help shows them).
defaults:
  - base_parkour_env
  - _self_

name: small
num_envs: 256          # EP 6144; 256 x 24 steps a batch: with 2 epochs the update costs what the collection does (docs/cpu_training.md)
terrain:
  num_rows: 4          # easy levels only: difficulty row/3
  num_cols: 6          # one column per type
  weights: [0.1, 0.1, 0.2, 0.2, 0.2, 0.2]
  seed: 0
rewards:               # paper Table III coefficients except these; override per term, null drops one
  # With EP's weights 98% of the first batch's steps (std 1.0) and 81% at std 0.5 have a
  # total below 0, clipped to 0: no signal. A quarter of EP's smoothness penalties and
  # twice its tracking weight leave the run a reward to climb (docs/cpu_training.md).
  tracking_goal_vel: 3.0    # EP 1.5
  ang_vel_xy: -0.0125       # EP -0.05
  dof_acc: -6.25e-8         # EP -2.5e-7
  action_rate: -0.025       # EP -0.1
  # off, as it was in every run of rounds 1-7 until the env gated it by difficulty:
  # EP's gate (terrain_levels > 3) never fired on 4 rows; on every row it did not help (round 7)
  feet_edge: null           # EP -1.0 on rows of difficulty >= 4/9 (env.feet_edge_min_difficulty)
termination_penalty: -3.0  # EP 0: with the reward clipped at 0 a fall cost nothing; over 4 seeds with the 0.4 m goal radius -3 fell in 17% of the episodes against -2's 26% (docs/cpu_training.md, rounds 3-6; -5 stood still)
randomization:
  com_offset: [-0.05, 0.05]   # narrower than the paper's +-0.2 m for the short run
curriculum:
  max_init_level: 0    # everyone starts on the easiest row: any level above 0 was earned
episode_length_s: 10.0   # paper 20 s; shorter episodes give a short CPU run more curriculum updates
random_initial_episode_length: true  # rsl_rl init_at_random_ep_len: time-outs not in lockstep
goal_reach_radius: 0.4   # EP 0.2: a robot that passes a goal 0.2-0.4 m off turns back to it, and those U-turns were most falls on flat tiles (docs/cpu_training.md, round 5)
