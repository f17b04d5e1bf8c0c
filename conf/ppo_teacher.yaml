# Phase 1: the privileged PPO teacher (EP's hyperparameters: legged_robot_config.py, LeggedRobotCfgPPO).
# `python recipes/ppo_teacher.py model=moe` is the small CPU run; `env=paper device=cuda`
# is paper scale (6144 envs x 24 steps per iteration).
# Its own fields (seed, device, resume, ..., distributed, checkpoint) are TeacherRunConfig's,
# DistributedConfig's and CheckpointConfig's defaults (base_ppo_teacher: parkour_torchrl/configs.py),
# where each is described (--help shows them); this file lists what differs.
defaults:
  - model: moe
  - env: small
  - algo: ${env}      # the env's own PPO settings: algo/small.yaml (the CPU preset) or algo/paper.yaml (EP's); algo=<name> picks another
  - logger: wandb
  - base_ppo_teacher  # after the groups: the composed config keeps their order (model, env, algo, logger, then these)
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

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
