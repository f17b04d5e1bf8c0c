# EP's PPO hyperparameters (legged_gym/envs/base/legged_robot_config.py, LeggedRobotCfgPPO;
# extreme-parkour's legged_robot_config.py): the algo of env=paper, unchanged from EP. They are
# PPOConfig's defaults (base_ppo: parkour_torchrl/utils/recipe_config.py), where each field is
# described (--help shows them); this file departs from none.
defaults:
  - base_ppo
  - _self_
