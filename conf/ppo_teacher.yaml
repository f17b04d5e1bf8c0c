# Phase 1: the privileged PPO teacher (EP's hyperparameters: legged_robot_config.py, LeggedRobotCfgPPO).
# `python recipes/ppo_teacher.py model=moe` is the small CPU run; `env=paper device=cuda`
# is paper scale (6144 envs x 24 steps per iteration).
defaults:
  - model: moe
  - env: small
  - logger: wandb
  - _self_

imports: []          # your modules or .py files, imported first: e.g. a terrain type registered by name (examples/custom_terrain_type.py)
seed: 0
device: cpu
exp_name: ppo_teacher_${model.name}
resume: null          # a checkpoint (.../checkpoints/last.pt) to continue from: its config, these overrides on top, in its run folder
noise: true           # paper Table II noise and contact flips on the actor's observations
torch_threads: 1      # intra-op threads of torch on CPU (the simulation has its own); null: torch's default

algo:
  max_iterations: 100
  max_minutes: null     # wall-clock budget: stop after the iteration that passes it (checkpoint, plot, evaluation as for a finished run)
  steps_per_env: 24     # policy steps per env per iteration
  epochs: 5
  num_minibatches: 4
  lr: 2.0e-4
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

distributed:
  # Read under torchrun only (`torchrun --nproc_per_node=N recipes/ppo_teacher.py ...`): every rank
  # steps its own env.num_envs envs (the setting is per rank), rank 0 logs and checkpoints.
  timeout_s: 600        # how long a collective waits for the other ranks before the job ends with an error
  verify_every: 10      # log dist/parameter_spread (max |param - rank 0's|, 0 when in sync) every this many iterations; null never

checkpoint:
  every: 50             # also writes checkpoints/iter_<n>.pt; last.pt is refreshed every iteration

hydra:
  run:
    # A resumed run continues in its checkpoint's run folder (resolver registered by the recipe).
    dir: ${resume_run_dir:${resume},outputs/ppo_teacher/${model.name}/${now:%Y-%m-%d_%H-%M-%S}}
  output_subdir: ${resume_output_subdir:${resume},${now:%Y-%m-%d_%H-%M-%S}}
  job:
    chdir: false
