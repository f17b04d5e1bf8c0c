# Expert analysis of a MoE teacher or student checkpoint (paper Sec. IV, Fig. 4):
#   python recipes/analyze_experts.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
# Utilisation per expert on the checkpoint's own training env (its saved config.env), the
# gates along a box trial with the feet's contact phases, and the gradient of each
# expert's gate with respect to each component of the 591-wide actor input.
defaults:
  - override hydra/help: recipe  # --help describes the fields (conf/hydra/help/recipe.yaml)
  - _self_

checkpoint: null          # required: a checkpoint of recipes/ppo_teacher.py model=moe, or of its student
seconds: 10.0             # rollout on the training env (s), one episode per env, deterministic actions
num_envs: null            # null: the training env's env.num_envs
levels: initial           # initial: the env's own initial rows; spread: every row of each column
seed: 0                   # the env's seed, for both rollouts
box_height: 0.32          # the box trial: make_box_course(box_height), the paper's 32 cm box
box_envs: 4               # robots on the box course (the one that gets farthest is plotted)
box_seconds: 8.0          # length of the box trial (s)
attribution_tokens: 8192  # tokens of the training rollout sampled for its attribution; null: all
dead_fraction: 0.1        # nearly dead: a token share below dead_fraction / num_experts
noise: false              # paper Table II observation noise and contact flips on the actor's inputs
device: cpu
torch_threads: 1          # intra-op threads of torch on CPU; null: torch's default

hydra:
  callbacks:
    sweep_report:  # after a multirun (-m), names the jobs that failed and exits with their status (2: bad input)
      _target_: parkour_torchrl.utils.hydra_app.SweepReport
  run:
    dir: outputs/analyze_experts/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
