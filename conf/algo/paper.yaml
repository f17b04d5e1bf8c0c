# EP's PPO hyperparameters (legged_gym/envs/base/legged_robot_config.py, LeggedRobotCfgPPO;
# extreme-parkour's legged_robot_config.py): the algo of env=paper, unchanged from EP.
max_iterations: 100
max_minutes: null     # wall-clock budget: stop after the iteration that passes it (checkpoint, plot, evaluation as for a finished run)
steps_per_env: 24     # policy steps per env per iteration
epochs: 5
num_minibatches: 4
lr: 2.0e-4
final_lr: null        # a number: the lr falls on a line from lr to it over max_iterations (CleanRL's anneal_lr); EP adapts it to the KL instead
adaptive_kl: true
target_kl: 0.01
min_lr: 1.0e-5
max_lr: 1.0e-2
gamma: 0.99
lmbda: 0.95
clip_epsilon: 0.2
entropy_coeff: 0.01
critic_coeff: 1.0
max_grad_norm: 1.0
init_action_std: 1.0
roa_max_coeff: 0.1
roa_start: 2000
roa_ramp: 3000
history_update_every: 20
# EP turns on the one-step action delay after 8000 iterations of a run from scratch
# (delay_update_global_steps = 24 * 8000); null never does. The small CPU runs (100-300
# iterations) never get there: the delay is a refinement of a policy that already walks.
action_delay_from_iteration: 8000
history_lr: 2.0e-4
velocity_lr: 1.0e-4    # EP: the estimator has its own Adam at 1e-4 and its own gradient clip
