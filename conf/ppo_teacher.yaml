# Phase 1: the privileged PPO teacher (EP's hyperparameters: legged_robot_config.py, LeggedRobotCfgPPO).
# `python recipes/ppo_teacher.py model=moe` is the small CPU run; `env=paper device=cuda`
# is paper scale (6144 envs x 24 steps per iteration).
defaults:
  - model: moe
  - env: small
  - algo: ${env}      # the env's own PPO settings: algo/small.yaml (the CPU preset) or algo/paper.yaml (EP's); algo=<name> picks another
  - logger: wandb
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

imports: []          # your modules or .py files, imported first: e.g. a terrain type registered by name (examples/custom_terrain_type.py)
seed: 0
device: cpu
exp_name: ppo_teacher_${model.name}
resume: null          # a checkpoint (.../checkpoints/last.pt) to continue from: its config, these overrides on top, in its run folder
noise: true           # paper Table II noise and contact flips on the actor's observations
torch_threads: 1      # intra-op threads of torch on CPU (the simulation has its own); null: torch's default
update_threads: 2     # intra-op threads during the PPO update on CPU, while the simulation is idle (2,660 -> 3,210 env steps/s on 2 idle cores; on a loaded machine use 1); null: torch_threads

distributed:
  # Read under torchrun only (`torchrun --nproc_per_node=N recipes/ppo_teacher.py ...`): every rank
  # steps its own env.num_envs envs (the setting is per rank), rank 0 logs and checkpoints.
  timeout_s: 600        # how long a collective waits for the other ranks before the job ends with an error
  verify_every: 10      # log dist/parameter_spread (max |param - rank 0's|, 0 when in sync) every this many iterations; null never

checkpoint:
  every: 50             # also writes checkpoints/iter_<n>.pt; last.pt is refreshed every iteration

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    # A resumed run continues in its checkpoint's run folder (resolver registered by the recipe).
    dir: ${resume_run_dir:${resume},outputs/ppo_teacher/${model.name}/${now:%Y-%m-%d_%H-%M-%S}}
  output_subdir: ${resume_output_subdir:${resume},${now:%Y-%m-%d_%H-%M-%S}}
  job:
    chdir: false
