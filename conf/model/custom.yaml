# Your own actor network, defined outside the package (examples/custom_actor.py):
#   python recipes/ppo_teacher.py model=custom model.network=examples/custom_actor.py:ResidualMLP
# The spec is saved in the checkpoints, so evaluation, export and the student rebuild it.
# CustomModelConfig's fields (base_custom: parkour_torchrl/utils/recipe_config.py), where each is described.
defaults:
  - base_custom
  - _self_
