# Expert analysis of a MoE teacher or student checkpoint (paper Sec. IV, Fig. 4):
#   python recipes/analyze_experts.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
# Utilisation per expert on the checkpoint's own training env (its saved config.env), the
# gates along a box trial with the feet's contact phases, and the gradient of each
# expert's gate with respect to each component of the 591-wide actor input.
# Its fields are AnalyzeExpertsConfig's defaults (base_analyze_experts: parkour_torchrl/configs.py), where each is
# described (--help shows them).
defaults:
  - base_analyze_experts
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: outputs/analyze_experts/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
