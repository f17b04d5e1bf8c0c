# Deterministic evaluation of a teacher checkpoint against zero actions (a standing robot):
#   python recipes/evaluate.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
# The env is the checkpoint's own training env (its saved config.env); these settings
# override only what is listed here.
checkpoint: null      # required: a checkpoint written by recipes/ppo_teacher.py
seconds: 10.0         # evaluated episode length (s)
seed: 0               # the env's seed (randomisation, commands, pushes): the same for policy and baseline
num_envs: null        # null: the training env's env.num_envs
levels: initial       # initial: the env's own initial rows (small.yaml: all on row 0); spread: every row of each column
noise: false          # paper Table II observation noise and contact flips on the actor's inputs
device: cpu
torch_threads: 1      # intra-op threads of torch on CPU; null: torch's default

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
