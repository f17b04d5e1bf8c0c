"""Export a trained student (or teacher) as self-contained artifacts and check their round trip.

    python recipes/export.py checkpoint=outputs/student/<time>/checkpoints/last.pt
    python recipes/export.py checkpoint=<teacher or student ckpt> policy=teacher formats=[torchscript]

Writes, in the run folder (``outputs/export/<time>/``, or ``hydra.run.dir=<folder>``),
one artifact per format (:data:`parkour_torchrl.deploy.EXPORT_FORMATS`:
``<kind>_<actor>.pt`` TorchScript, ``.pt2`` ``torch.export``, ``.onnx``), each loaded
back and run on ``check_steps`` recorded policy steps against the eager module; the
largest absolute difference over every output must stay within ``tolerance``. A
student's inputs are recorded from its own deployment pipeline (a plain-MuJoCo box
run, :mod:`parkour_torchrl.deploy.mujoco_trial`; needs ``MUJOCO_GL=egl`` headless), a
teacher's from the env (its privileged inputs). Prints a table (format, status, size,
max error) and writes ``export.json``. A format that cannot export (ONNX without its
packages) is reported and skipped, the others still written; the exit status is 1 unless
every format asked for gave an artifact whose round trip is within the tolerance on
``check_steps`` steps (a policy that outputs NaN or inf fails it).
Bad input (a missing or unreadable checkpoint, an unknown option, a value out of range)
is one line on stderr and exit status 2.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from parkour_torchrl.deploy import (
    ARTIFACT_SUFFIXES,
    EXPORT_FORMATS,
    StudentDeployPolicy,
    artifact_metadata,
    deploy_policy_from_checkpoint,
    export_policy,
    load_artifact,
    round_trip_error,
)
from parkour_torchrl.configs import RECIPE_SECTIONS, ExportConfig, field_names, register_configs, unknown_override
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils.hydra_app import register_recipe_help, sweep_job
from parkour_torchrl.utils import exit_on_config_error

def record_inputs(policy: torch.nn.Module, steps: int, seed: int) -> list[tuple[torch.Tensor, ...]]:
    """``steps`` input tuples of ``policy`` as it runs: a student in the plain-MuJoCo box run, a teacher in the env."""
    if isinstance(policy, StudentDeployPolicy):
        from parkour_torchrl.deploy.mujoco_trial import DepthRenderer, Sim2SimConfig, deploy_scene, run_trial
        from parkour_torchrl.terrain import make_box_course

        config = Sim2SimConfig(trials=1, seed=seed, seconds=steps * 0.02 + 1e-9)
        course = make_box_course(config.box_height)
        model = deploy_scene(course)
        renderer = DepthRenderer(model)
        recorded: list[tuple[torch.Tensor, ...]] = []
        try:
            with torch.no_grad():
                # a trial ends early when the robot falls (or the policy outputs NaN): the next trials go on
                for trial in range(steps):
                    record = run_trial(policy, model, course, renderer, config, seed + trial,
                                       hidden_size=policy.hidden_size, record_steps=steps - len(recorded))
                    recorded.extend(record.recorded_inputs)
                    if len(recorded) >= steps or not record.recorded_inputs:
                        break
        finally:
            renderer.close()
        return recorded[:steps]
    return _teacher_inputs(policy, steps, seed)


def _teacher_inputs(policy: torch.nn.Module, steps: int, seed: int) -> list[tuple[torch.Tensor, ...]]:
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import step_mdp

    from parkour_torchrl import layout
    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.modules.teacher import ACTOR_PROPRIO_KEY, PROPRIO_HISTORY_KEY, teacher_env_transforms

    env = TransformedEnv(ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 6}, num_threads=1, seed=seed),
                         teacher_env_transforms(noise=False))
    keys = (ACTOR_PROPRIO_KEY, PROPRIO_HISTORY_KEY, layout.HEADING_KEY, layout.SCANDOTS_KEY, layout.PRIV_PHYS_KEY,
            layout.PRIV_ROBOT_KEY)
    recorded = []
    td = env.reset()
    with torch.no_grad():
        for _ in range(steps):
            inputs = tuple(td.get(key).clone() for key in keys)
            recorded.append(inputs)
            td.set("action", policy(*inputs)[1])
            td = step_mdp(env.step(td))
    return recorded


def export(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Exports ``cfg.checkpoint``'s policy in ``cfg.formats``; returns what ``export.json`` holds."""
    ExportConfig.from_config(cfg)  # every check, before anything is loaded
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    policy, source = deploy_policy_from_checkpoint(cfg.checkpoint, cfg.policy)
    kind = "student" if isinstance(policy, StudentDeployPolicy) else "teacher"
    recorded = record_inputs(policy, cfg.check_steps, cfg.seed)
    metadata = artifact_metadata(policy, **source)
    run_dir = Path(run_dir)
    rows = []
    for fmt in cfg.formats:
        path = run_dir / f"{kind}_{source['actor']}{ARTIFACT_SUFFIXES[fmt]}"
        row: dict[str, Any] = {"format": fmt, "path": str(path)}
        try:
            export_policy(policy, fmt, path, metadata)
        except ImportError as error:
            row.update(status="skipped", reason=f"{error} (pip install onnx onnxscript onnxruntime)")
        except Exception as error:  # an exporter's failure is a finding to report, not a crash
            row.update(status="failed", reason=f"{type(error).__name__}: {str(error).splitlines()[0][:300]}")
        else:
            error = round_trip_error(policy, load_artifact(path), recorded)
            row.update(size_bytes=path.stat().st_size)
            if math.isnan(error):  # JSON has no NaN: the reason says it
                row.update(status="non-finite outputs", reason="the policy or its artifact outputs NaN or inf")
            elif len(recorded) < cfg.check_steps:
                row.update(status="checked on too few steps", max_abs_error=error,
                           reason=f"{len(recorded)} of check_steps={cfg.check_steps} recorded")
            else:
                row.update(status="ok" if error <= cfg.tolerance else "round trip beyond tolerance",
                           max_abs_error=error)
        rows.append(row)
    report = {**source, "kind": kind, "recorded_steps": len(recorded), "tolerance": cfg.tolerance, "artifacts": rows}
    out = run_dir / "export.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"{kind} ({source['actor']}) of {cfg.checkpoint}, round trip on {len(recorded)} recorded steps\n")
    print("| format | status | size (MB) | max abs error |\n|---|---|---:|---:|")
    for row in rows:
        size = f"{row['size_bytes'] / 1e6:.1f}" if "size_bytes" in row else "-"
        err = f"{row['max_abs_error']:.2e}" if "max_abs_error" in row else row.get("reason", "-")
        print(f"| {row['format']} | {row['status']} | {size} | {err} |")
    print(f"\nwrote {out}")
    return report


def check_options(argv: list[str]) -> None:
    """Refuses an override of a key ``conf/export.yaml`` does not have, in one line (Hydra's own message is several).

    Raises:
        ConfigError: naming the key and the allowed ones (:class:`~parkour_torchrl.configs.ExportConfig`'s fields).
    """
    key = unknown_override(argv, ExportConfig)
    if key is not None:
        raise ConfigError(f"unknown option {key!r}; allowed: {', '.join(field_names(ExportConfig))}")


register_configs()  # base_export, ExportConfig's defaults, which conf/export.yaml builds on
register_recipe_help(__doc__, RECIPE_SECTIONS["export"])  # its --help (conf/hydra/help/recipe.yaml)


@hydra.main(config_path="../conf", config_name="export", version_base="1.3")
@sweep_job  # under -m, bad input fails its own job and the sweep goes on
def main(cfg: DictConfig) -> None:
    with exit_on_config_error("export"):
        report = export(cfg, HydraConfig.get().runtime.output_dir)
    status = exit_status(report)
    if status:
        raise SystemExit(status)


def exit_status(report: dict[str, Any]) -> int:
    """0 when every format asked for gave an artifact whose round trip passed, else 1 (a skipped one, no onnx, too)."""
    return 0 if all(row["status"] == "ok" for row in report["artifacts"]) else 1


if __name__ == "__main__":
    with exit_on_config_error("export"):
        check_options(sys.argv[1:])
    main()
