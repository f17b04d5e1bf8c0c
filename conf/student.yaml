# Phase 2: the depth student distilled from a teacher checkpoint by DAgger (EP: rsl_rl
# on_policy_runner.py, learn_vision; ppo.py, update_depth_actor). The student's networks
# are the teacher checkpoint's (its actor, ROA history encoder and velocity estimator),
# so there is no model group. `python recipes/student.py` is the small CPU run from the
# newest outputs/ppo_teacher/*/*/checkpoints/last.pt; `teacher=<checkpoint>` picks one.
defaults:
  - base_student    # algo, student: DAggerConfig's and StudentNetConfig's defaults (utils/recipe_config.py)
  - env: small
  - logger: wandb
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

imports: []          # your modules or .py files, imported first: e.g. a terrain type registered by name (examples/custom_terrain_type.py)
seed: 0
device: cpu
exp_name: student
teacher: null         # a teacher checkpoint (recipes/ppo_teacher.py's checkpoints/last.pt or a weights-only copy); null: the newest under outputs/ppo_teacher
teacher_physics: privileged  # the labelling teacher's physics latent: privileged (priv_phys, how it was trained to act) or history (its ROA history encoder, as EP labels; sound once ROA has run, EP's 2000 iterations on)
resume: null          # a student checkpoint to continue from: its config (and its teacher, stored in it), these overrides on top, in its run folder
noise: true           # paper Table II noise and contact flips on the proprio the student reads
depth_mode: train     # the depth pipeline's mode: train (EP's noisy depth for DAgger) or deploy
torch_threads: 1      # intra-op threads of torch on CPU (the simulation has its own); null: torch's default
update_threads: null  # intra-op threads during the DAgger update on CPU, while the simulation is idle (conf/ppo_teacher.yaml uses 2); null: torch_threads. 2 ran the update 2.3-3.5x slower than 1 beside two training runs on 2 cores (2026-12-24)

env:
  # The small env group with the head camera. Its CNN on every step's image is the cost
  # of a student iteration on a CPU, hence fewer envs than the teacher's 256; the paper's
  # student (EP) uses 192 camera envs: env=paper env.num_envs=192 device=cuda.
  num_envs: 16
  depth_camera: true

distributed:
  # Read under torchrun only (`torchrun --nproc_per_node=N recipes/student.py ...`): every rank
  # steps its own env.num_envs envs (the setting is per rank), rank 0 logs and checkpoints.
  timeout_s: 600        # how long a collective waits for the other ranks before the job ends with an error
  verify_every: 10      # log dist/parameter_spread (max |param - rank 0's|, 0 when in sync) every this many iterations; null never

checkpoint:
  every: 10             # last.pt (resumable, ~4x the weights: Adam's state) and the weights-only student.pt every this many iterations and at the run's end; iter_<n>.pt too

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: ${resume_run_dir:${resume},outputs/student/${now:%Y-%m-%d_%H-%M-%S}}
  output_subdir: ${resume_output_subdir:${resume},${now:%Y-%m-%d_%H-%M-%S}}
  job:
    chdir: false
