# Phase 2: the depth student distilled from a teacher checkpoint by DAgger (EP: rsl_rl
# on_policy_runner.py, learn_vision; ppo.py, update_depth_actor). The student's networks
# are the teacher checkpoint's (its actor, ROA history encoder and velocity estimator),
# so there is no model group. `python recipes/student.py` is the small CPU run (55 minutes:
# algo.max_minutes) from the newest outputs/ppo_teacher/*/*/checkpoints/last.pt, else the
# committed pretrained/teacher_moe_cpu.pt; `teacher=<checkpoint>` picks one. EP's scale:
# env=paper env.num_envs=192 device=cuda algo.max_minutes=null algo.max_iterations=<n>.
# Its own fields, algo and student are StudentRunConfig's, DAggerConfig's and StudentNetConfig's
# defaults (base_student: parkour_torchrl/configs.py), where each is described (--help shows
# them); this file lists what differs.
defaults:
  - base_student
  - env: small
  - logger: wandb
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

env:
  # The small env group with the head camera. Its CNN on every step's image is the cost
  # of a student iteration on a CPU, hence fewer envs than the teacher's 256; the paper's
  # student (EP) uses 192 camera envs: env=paper env.num_envs=192 device=cuda.
  num_envs: 16
  depth_camera: true

checkpoint:
  every: 10             # last.pt (resumable, ~4x the weights: Adam's state) and the weights-only student.pt every this many iterations and at the run's end
  snapshot_every: 500   # iter_<n>.pt (133 MB each): at every 10 a 55-minute run kept 183 of them, 23 GB

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: ${resume_run_dir:${resume},outputs/student/${now:%Y-%m-%d_%H-%M-%S}}
  output_subdir: ${resume_output_subdir:${resume},${now:%Y-%m-%d_%H-%M-%S}}
  job:
    chdir: false
