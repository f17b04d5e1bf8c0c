# The recipes' --help (parkour_torchrl.utils.hydra_app.recipe_help): what the recipe does, the
# config groups it composes, and every field with its value, its comment in these YAML files and
# the values its schema allows. Hydra's own help listed every folder of conf/ and no description.
app_name: ${hydra.job.name}
header: ""
footer: ""
template: ${recipe_help:}
