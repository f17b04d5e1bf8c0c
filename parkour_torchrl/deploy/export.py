"""Export a trained policy as a self-contained artifact, load it back, check the round trip.

Three formats of the same :mod:`~parkour_torchrl.deploy.policy` module:

- ``"torchscript"`` (``.pt``): ``torch.jit.trace``, loaded by ``torch.jit.load``;
- ``"torch_export"`` (``.pt2``): ``torch.export.export`` with a dynamic batch,
  loaded by ``torch.export.load``;
- ``"onnx"`` (``.onnx``): ``torch.onnx.export``, run by onnxruntime (the ``onnx``,
  ``onnxscript`` and ``onnxruntime`` packages, which the project does not install).

The first two need only torch at run time. Every artifact carries its metadata (a
JSON document: what it is, its inputs and outputs with their shapes, the control
rate, gains, limits, default pose and the camera and depth figures the deployment
code needs), in the TorchScript and ``torch.export`` archives as an extra file
:data:`METADATA_FILE`, in ONNX as a metadata property of that name.

Examples:
    >>> import tempfile, torch
    >>> from parkour_torchrl.modules.teacher import TeacherModel
    >>> from parkour_torchrl.modules.student import StudentModel
    >>> policy = StudentDeployPolicy(StudentModel(TeacherModel("mlp_small")).eval())
    >>> path = export_policy(policy, "torchscript", tempfile.mkdtemp() + "/student.pt")
    >>> artifact = load_artifact(path)
    >>> artifact.metadata["kind"], artifact.input_names[:2]
    ('student', ('proprio', 'proprio_history'))
    >>> inputs = policy.example_inputs()
    >>> round_trip_error(policy, artifact, [inputs]) < 1e-5
    True
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import warnings
import zipfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from parkour_torchrl import layout
from parkour_torchrl.deploy.policy import StudentDeployPolicy, TeacherDeployPolicy
from parkour_torchrl.errors import CheckpointError, CheckpointNotFoundError, ConfigError
from parkour_torchrl.robots import go2

__all__ = [
    "ARTIFACT_SUFFIXES",
    "DeployArtifact",
    "EXPORT_FORMATS",
    "METADATA_FILE",
    "artifact_metadata",
    "deploy_policy_from_checkpoint",
    "export_policy",
    "load_artifact",
    "round_trip_error",
]

EXPORT_FORMATS: tuple[str, ...] = ("torchscript", "torch_export", "onnx")
ARTIFACT_SUFFIXES: dict[str, str] = {"torchscript": ".pt", "torch_export": ".pt2", "onnx": ".onnx"}
METADATA_FILE = "parkour_deploy.json"
METADATA_VERSION = 1
# the batch size the trace and export run at: not 1, which torch.export would
# specialise, and small
_TRACE_BATCH = 2


def artifact_metadata(policy: StudentDeployPolicy | TeacherDeployPolicy, **extra: Any) -> dict[str, Any]:
    """The JSON-able description an artifact carries: inputs, outputs and the figures deployment needs.

    Args:
        policy: the module being exported.
        **extra: entries added as they are (the checkpoint's path, iteration, actor name).

    Examples:
        >>> from parkour_torchrl.modules.teacher import TeacherModel
        >>> meta = artifact_metadata(TeacherDeployPolicy(TeacherModel("mlp_small")))
        >>> meta["kind"], meta["inputs"][3], meta["policy_dt"]
        ('teacher', {'name': 'scandots', 'shape': [-1, 132], 'privileged': True}, 0.02)
    """
    from parkour_torchrl.sensors.depth_camera import DepthCameraConfig
    from parkour_torchrl.transforms.depth import DepthPipelineConfig

    kind = "student" if isinstance(policy, StudentDeployPolicy) else "teacher"
    privileged = {"scandots", "priv_phys", "priv_robot", "heading"} if kind == "teacher" else set()
    inputs = [{"name": name, "shape": [-1, *tensor.shape[1:]], "privileged": name in privileged}
              for name, tensor in zip(policy.input_names, policy.example_inputs(1))]
    with torch.no_grad():
        outputs = policy(*policy.example_inputs(1))
    camera = DepthCameraConfig()
    depth = DepthPipelineConfig()
    meta: dict[str, Any] = {
        "format_version": METADATA_VERSION,
        "kind": kind,
        "inputs": inputs,
        "outputs": [{"name": name, "shape": [-1, *tensor.shape[1:]]} for name, tensor in zip(policy.output_names, outputs)],
        "policy_dt": go2.POLICY_DT, "sim_dt": go2.SIM_DT, "decimation": go2.DECIMATION,
        "joint_names": list(go2.JOINT_NAMES), "default_joint_pos": list(go2.DEFAULT_JOINT_POS_VEC),
        "kp": go2.KP, "kd": go2.KD, "action_scale": go2.ACTION_SCALE, "action_clip": go2.ACTION_CLIP,
        "torque_limit": list(go2.TORQUE_LIMIT_VEC),
        "proprio_layout": [[name, width, scale] for name, width, scale in layout.PROPRIO_LAYOUT],
        "history_len": layout.HISTORY_LEN,
    }
    if kind == "student":
        meta["depth"] = {
            "raw_hw": [camera.height, camera.width], "processed_hw": list(layout.DEPTH_PROCESSED_HW),
            "min_depth": depth.min_depth, "max_depth": depth.max_depth, "far": camera.far,
            "update_interval": camera.update_interval,
            # the nominal mount: the centre of each randomised range (DepthCameraConfig(randomize=False))
            "camera_pos": list(camera.pos_mean),
            "camera_rpy_deg": [sum(camera.roll_deg) / 2, sum(camera.pitch_deg) / 2, sum(camera.yaw_deg) / 2],
            "horizontal_fov_deg": sum(camera.horizontal_fov_deg) / 2,
        }
    meta.update(extra)
    return meta


def deploy_policy_from_checkpoint(path: str | Path, policy: str = "auto") -> tuple[nn.Module, dict[str, Any]]:
    """The deploy module of a checkpoint's student or teacher, in eval mode, and metadata about its source.

    Args:
        path: a ``recipes/student.py`` or ``recipes/ppo_teacher.py`` checkpoint (or a
            weights-only copy of one).
        policy: ``"student"``, ``"teacher"`` (a student checkpoint stores its teacher)
            or ``"auto"`` (the checkpoint's own kind).

    Raises:
        CheckpointNotFoundError: no file at ``path``.
        CheckpointError: an unreadable checkpoint, or one that holds no such policy.
        ConfigError: an unknown ``policy``.

    Examples:
        >>> deploy_policy_from_checkpoint("/nonexistent/last.pt")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.CheckpointNotFoundError: checkpoint=/nonexistent/last.pt: no such file
    """
    from parkour_torchrl.modules.student import StudentModel
    from parkour_torchrl.modules.teacher import TeacherModel
    from parkour_torchrl.utils.checkpoint import load_checkpoint, load_model_state

    if policy not in ("auto", "student", "teacher"):
        raise ConfigError(f"policy must be one of ('auto', 'student', 'teacher'), got {policy!r}")
    if not Path(path).is_file():
        raise CheckpointNotFoundError(f"checkpoint={path}: no such file")
    checkpoint = load_checkpoint(path)  # once: a student's is 133 MB
    config = checkpoint.get("model_config")
    if not isinstance(config, Mapping) or "model" not in checkpoint:
        raise CheckpointError(f"checkpoint={path} holds no model/model_config: not a checkpoint of "
                              "recipes/ppo_teacher.py or recipes/student.py")
    kind = config.get("kind", "teacher")
    wanted = kind if policy == "auto" else policy
    source = {"checkpoint": str(Path(path).resolve()), "iteration": checkpoint.get("iteration"),
              "actor": config.get("actor_name")}
    try:
        if wanted == "student":
            if kind != "student":
                raise CheckpointError(f"checkpoint={path} is a teacher checkpoint: policy=student needs one of "
                                      "recipes/student.py")
            model = StudentModel.from_config(config)
            load_model_state(model, checkpoint, path=path)
            return StudentDeployPolicy(model.deploy()).eval(), source
        if kind == "student":  # the teacher a student checkpoint stores
            extra = checkpoint.get("extra") or {}
            if "teacher_config" not in extra or "teacher_model" not in extra:
                raise CheckpointError(f"checkpoint={path} is a student checkpoint without its teacher's weights")
            teacher = TeacherModel.from_config(extra["teacher_config"])
            teacher.load_state_dict(extra["teacher_model"])
            source["actor"] = extra["teacher_config"].get("actor_name")
        else:
            teacher = TeacherModel.from_config(config)
            load_model_state(teacher, checkpoint, path=path)
    except (ValueError, TypeError, KeyError, RuntimeError) as error:
        if isinstance(error, CheckpointError):
            raise
        raise CheckpointError(f"checkpoint={path}: its networks do not rebuild ({error})") from None
    return TeacherDeployPolicy(teacher.eval()).eval(), source


@contextlib.contextmanager
def _quiet_tracing() -> Iterator[None]:
    # The tracers warn about shape checks turned into constants (every dimension but the
    # batch is fixed by the layout) and about nn.GRU's flat-weight list; neither changes
    # the artifact, which round_trip_error checks against the eager module.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message=".*were assigned during export.*")
        warnings.filterwarnings("ignore", message=".*_flat_weights.*")
        yield


def export_policy(policy: StudentDeployPolicy | TeacherDeployPolicy, fmt: str, path: str | Path,
                  metadata: Mapping[str, Any] | None = None) -> Path:
    """Write ``policy`` as an artifact of format ``fmt`` to ``path``; returns the path.

    Args:
        policy: a deploy module (eval mode; its parameters are not changed).
        fmt: one of :data:`EXPORT_FORMATS`.
        path: the file to write (its folder is created).
        metadata: the artifact's metadata (default: :func:`artifact_metadata`).

    Raises:
        ConfigError: an unknown format.
        ImportError: ``"onnx"`` without the onnx packages.
    """
    if fmt not in EXPORT_FORMATS:
        raise ConfigError(f"format must be one of {EXPORT_FORMATS}, got {fmt!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(artifact_metadata(policy) if metadata is None else metadata)
    meta["format"] = fmt
    text = json.dumps(meta)
    inputs = policy.example_inputs(_TRACE_BATCH)
    policy = policy.eval()
    with torch.no_grad(), _quiet_tracing():
        if fmt == "torchscript":
            traced = torch.jit.trace(policy, inputs, check_trace=False)
            torch.jit.save(traced, str(path), _extra_files={METADATA_FILE: text})
        elif fmt == "torch_export":
            batch = torch.export.Dim("batch", min=1, max=4096)
            program = torch.export.export(policy, inputs, dynamic_shapes=[{0: batch} for _ in inputs])
            torch.export.save(program, str(path), extra_files={METADATA_FILE: text})
        else:
            _export_onnx(policy, inputs, path, text)
    return path


def _export_onnx(policy: nn.Module, inputs: tuple[torch.Tensor, ...], path: Path, text: str) -> None:
    import onnx  # noqa: F401 (a clear ImportError before the exporter's own)

    # the exporter's optimiser logs every pass at INFO, which a Hydra recipe shows
    quiet = [logging.getLogger(name) for name in ("onnxscript", "onnx_ir", "torch.onnx")]
    levels = [logger.level for logger in quiet]
    for logger in quiet:
        logger.setLevel(logging.WARNING)
    try:
        _onnx_program(policy, inputs, path, text)
    finally:
        for logger, level in zip(quiet, levels):
            logger.setLevel(level)


def _onnx_program(policy: nn.Module, inputs: tuple[torch.Tensor, ...], path: Path, text: str) -> None:
    import onnx

    batch = torch.export.Dim("batch", min=1, max=4096)
    program = torch.onnx.export(policy, inputs, dynamo=True, input_names=list(policy.input_names),
                                output_names=list(policy.output_names),
                                dynamic_shapes=[{0: batch} for _ in inputs], verbose=False)
    model = program.model_proto
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_FILE, text
    onnx.save(model, str(path))


class DeployArtifact:
    """A loaded artifact: call it with the input tensors (in :attr:`input_names` order) for its output tuple.

    Attributes:
        path: the file.
        format: one of :data:`EXPORT_FORMATS`.
        metadata: the artifact's metadata (:func:`artifact_metadata`).
        input_names, output_names: in call order.
    """

    def __init__(self, path: Path, fmt: str, metadata: dict[str, Any], run) -> None:
        self.path, self.format, self.metadata, self._run = path, fmt, metadata, run
        self.input_names = tuple(entry["name"] for entry in metadata["inputs"])
        self.output_names = tuple(entry["name"] for entry in metadata["outputs"])

    @property
    def kind(self) -> str:
        """``"student"`` or ``"teacher"``."""
        return self.metadata["kind"]

    def __call__(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if len(inputs) != len(self.input_names):
            raise ValueError(f"{self.path.name} takes {len(self.input_names)} inputs {self.input_names}, "
                             f"got {len(inputs)}")
        with torch.no_grad():
            return tuple(self._run(*inputs))

    def __repr__(self) -> str:
        return f"DeployArtifact({self.kind}, {self.format}, {self.path})"


def load_artifact(path: str | Path) -> DeployArtifact:
    """Load an artifact written by :func:`export_policy` (the format from its suffix).

    Raises:
        ConfigError: a missing file, an unknown suffix, or a file that is no artifact of this library.

    Examples:
        >>> load_artifact("/nonexistent/student.pt")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: artifact=/nonexistent/student.pt: no such file
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"artifact={path}: no such file")
    by_suffix = {suffix: fmt for fmt, suffix in ARTIFACT_SUFFIXES.items()}
    fmt = by_suffix.get(path.suffix)
    if fmt is None:
        raise ConfigError(f"artifact={path}: the suffix must be one of {tuple(by_suffix)} "
                          f"({', '.join(EXPORT_FORMATS)}), got {path.suffix!r}")
    training = _training_checkpoint_kind(path)
    if training is not None:
        raise ConfigError(f"artifact={path} is a training checkpoint ({training}), not an exported artifact: "
                          f"export it first with `python recipes/export.py checkpoint={path}`")
    try:
        if fmt == "torchscript":
            extra = {METADATA_FILE: ""}
            module = torch.jit.load(str(path), _extra_files=extra, map_location="cpu")
            text, run = extra[METADATA_FILE], module
        elif fmt == "torch_export":
            extra = {METADATA_FILE: ""}
            program = torch.export.load(str(path), extra_files=extra)
            text, run = extra[METADATA_FILE], program.module()
        else:
            text, run = _load_onnx(path)
        metadata = json.loads(text)
    except (RuntimeError, ValueError, OSError, KeyError, zipfile.BadZipFile, EOFError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ConfigError(f"artifact={path} cannot be read as a {fmt} artifact of parkour_torchrl.deploy "
                          f"({path.stat().st_size} bytes; truncated or another kind of file): {reason}") from None
    if not isinstance(metadata, dict) or metadata.get("format_version") != METADATA_VERSION:
        raise ConfigError(f"artifact={path} carries no parkour_torchrl deploy metadata of version {METADATA_VERSION}")
    return DeployArtifact(path, fmt, metadata, run)


def _training_checkpoint_kind(path: Path) -> str | None:
    """``recipes/<x>.py``'s name for a training checkpoint at ``path`` (a pickled dict in a zip, no TorchScript), else None."""
    if not zipfile.is_zipfile(path):
        return None
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return None
    if any(n.endswith("/constants.pkl") for n in names) or not any(n.endswith("/data.pkl") for n in names) \
            or any(n.endswith(".json") or "/extra/" in n or "/serialized_exported_program" in n for n in names):
        return None
    return "recipes/ppo_teacher.py or recipes/student.py"


def _load_onnx(path: Path):
    import numpy as np
    import onnx
    import onnxruntime

    props = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]

    def run(*inputs: torch.Tensor) -> list[torch.Tensor]:
        feed = {name: np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32) for name, t in zip(names, inputs)}
        return [torch.from_numpy(out) for out in session.run(None, feed)]

    return props[METADATA_FILE], run


def round_trip_error(reference: nn.Module, artifact: DeployArtifact,
                     recorded_inputs: Iterable[Sequence[torch.Tensor]]) -> float:
    """The largest absolute difference between ``artifact``'s outputs and the eager ``reference``'s.

    Over every output tensor of every input tuple of ``recorded_inputs``; NaN when any
    output of either is NaN or infinite (a policy that outputs NaN passes no check).

    Examples:
        >>> from parkour_torchrl.modules.teacher import TeacherModel
        >>> policy = TeacherDeployPolicy(TeacherModel("mlp_small").eval())
        >>> class Same:  # an "artifact" that is the module itself
        ...     def __call__(self, *x): return policy(*x)
        >>> round_trip_error(policy, Same(), [policy.example_inputs(2)])
        0.0
    """
    worst = 0.0
    with torch.no_grad():
        for inputs in recorded_inputs:
            expected = reference(*inputs)
            actual = artifact(*inputs)
            for e, a in zip(expected, actual, strict=True):
                # max() would skip a NaN (max(0.0, nan) is 0.0): a NaN output, on either side, is no round trip
                if not (torch.isfinite(e).all() and torch.isfinite(a).all()):
                    return math.nan
                worst = max(worst, float((e - a.to(e.dtype)).abs().max()))
    return worst
