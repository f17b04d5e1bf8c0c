# Export a trained policy as self-contained artifacts and check their round trip:
#   python recipes/export.py checkpoint=outputs/student/<time>/checkpoints/last.pt
# Then run the sim-to-sim check on the box course:
#   MUJOCO_GL=egl python -m parkour_torchrl.deploy.sim2sim artifact=<out_dir>/student_moe.pt checkpoint=<the same checkpoint>
# Its fields are ExportConfig's defaults (base_export: parkour_torchrl/configs.py), where each is
# described (--help shows them).
defaults:
  - base_export
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: outputs/export/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
