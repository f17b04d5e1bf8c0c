# Deterministic evaluation of a teacher or student checkpoint against zero actions (a standing robot):
#   python recipes/evaluate.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
#   python recipes/evaluate.py checkpoint=<path> suite=[box] box_height=0.1 --video
# The envs are the checkpoint's own training env (its saved config.env); these settings
# override only what they name.
# Its fields are EvaluateConfig's defaults (base_evaluate: parkour_torchrl/configs.py), where each is
# described (--help shows them).
defaults:
  - base_evaluate
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
