# Deterministic evaluation of a teacher or student checkpoint against zero actions (a standing robot):
#   python recipes/evaluate.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
#   python recipes/evaluate.py checkpoint=<path> suite=[box] box_height=0.1 --video
# The envs are the checkpoint's own training env (its saved config.env); these settings
# override only what is listed here.
defaults:
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

checkpoint: null      # required: a checkpoint written by recipes/ppo_teacher.py or recipes/student.py
suite: [locomotion, parkour, box]   # any of them, run in this order
seed: 0               # the envs' seed (randomisation, commands, pushes, noise): the same for policy and baseline

# locomotion and parkour
seconds: 10.0         # evaluated episode length (s)
noise: false          # paper Table II observation noise and contact flips on the actor's inputs
num_envs: null        # locomotion: null is the training env's env.num_envs
levels: initial       # locomotion: initial: the env's own initial rows (small.yaml: all on row 0); spread: every row of each column
per_tile: 4           # parkour: envs on every (terrain type, difficulty row) tile of the training grid

# box: the paper's box test on make_box_course(box_height), the run's randomisation
trials: 20            # trials, one env each
box_height: 0.32      # m (paper: 32 cm)
box_time_limit: 30.0  # s to get on top, down the far side and to the final goal, 6.5 m from the spawn (at the slowest command, 0.3 m/s, 21.7 s)
disable_noise: false  # false: the deployment's observation noise and contact flips on (as on the robot); true: noise-free
video: false          # box_trial.mp4: the first policy's trial video_trial to its end, chase camera (MUJOCO_GL=egl); or --video
video_trial: 0        # which box trial the video films
video_size: [480, 360]  # the camera frame (the depth image and MoE gates are drawn beside it)

device: cpu
torch_threads: 1      # intra-op threads of torch on CPU; null: torch's default

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
