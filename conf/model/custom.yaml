# Your own actor network, defined outside the package (examples/custom_actor.py):
#   python recipes/ppo_teacher.py model=custom model.network=examples/custom_actor.py:ResidualMLP
# The spec is saved in the checkpoints, so evaluation, export and the student rebuild it.
name: custom
network: null        # "<module or file.py>:<class>": an nn.Module from the 591-wide actor input to the 12 action means
network_kwargs: null # its keyword arguments, e.g. model.network_kwargs="{width: 128, blocks: 2}"
