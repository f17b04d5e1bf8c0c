"""Deployment: the exported policy artifact, the robot-side depth and observations, a sim-to-sim runner.

- :mod:`.policy`: the student (and the privileged teacher) as tensor-in, tensor-out
  modules over a trained model's own networks, their joint targets clipped to the
  torque limits, the MoE evaluating only its top-k experts;
- :mod:`.export`: TorchScript, ``torch.export`` and ONNX artifacts with their
  metadata, :func:`load_artifact`, :func:`round_trip_error`
  (``python recipes/export.py checkpoint=<path>``);
- :mod:`.depth`: the deploy-mode depth pipeline on raw numpy frames;
- :mod:`.observations`: the proprio vector, its history and the heading from a plain
  ``MjModel``/``MjData``;
- :mod:`.mujoco_trial`: one Go2 in plain MuJoCo on the box course, depth from MuJoCo's
  ``Renderer``, the artifact at 50 Hz, a safety stop;
- :mod:`.sim2sim`: its command line, paired with the env's trials
  (``python -m parkour_torchrl.deploy.sim2sim artifact=<path>``).
"""

from parkour_torchrl.deploy.export import (
    ARTIFACT_SUFFIXES,
    EXPORT_FORMATS,
    artifact_metadata,
    deploy_policy_from_checkpoint,
    export_policy,
    load_artifact,
    round_trip_error,
)
from parkour_torchrl.deploy.policy import (
    StudentDeployPolicy,
    TeacherDeployPolicy,
    torque_limited_targets,
)

__all__ = [
    "ARTIFACT_SUFFIXES",
    "EXPORT_FORMATS",
    "StudentDeployPolicy",
    "TeacherDeployPolicy",
    "artifact_metadata",
    "deploy_policy_from_checkpoint",
    "export_policy",
    "load_artifact",
    "round_trip_error",
    "torque_limited_targets",
]
