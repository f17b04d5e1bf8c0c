# Export a trained policy as self-contained artifacts and check their round trip:
#   python recipes/export.py checkpoint=outputs/student/<time>/checkpoints/last.pt
# Then run the sim-to-sim check on the box course:
#   MUJOCO_GL=egl python -m parkour_torchrl.deploy.sim2sim artifact=<out_dir>/student_moe.pt checkpoint=<the same checkpoint>
defaults:
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

checkpoint: null      # required: a recipes/student.py or recipes/ppo_teacher.py checkpoint (or a weights-only copy)
policy: auto          # auto: the checkpoint's own kind; student; teacher (a student checkpoint stores its teacher)
formats: [torchscript, torch_export, onnx]  # any of these; onnx needs the onnx, onnxscript and onnxruntime packages
check_steps: 50       # policy steps whose inputs are recorded (a plain-MuJoCo box run for a student, the env for a teacher) for the round-trip check
tolerance: 1.0e-5     # the largest allowed |artifact - eager| over every output of every recorded step
seed: 0
torch_threads: 1      # intra-op threads of torch; null: torch's default

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: outputs/export/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
