"""Phase 2: distil the depth student from a teacher checkpoint by DAgger.

    python recipes/student.py                                   # 55 min on CPU: the newest teacher under outputs/ppo_teacher, else pretrained/
    python recipes/student.py teacher=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
    python recipes/student.py teacher=<ckpt> env.num_envs=8 algo.max_iterations=2 seed=0 logger=csv   # smoke run
    python recipes/student.py resume=outputs/student/<time>/checkpoints/last.pt algo.max_minutes=30   # 30 more minutes
    torchrun --nproc_per_node=2 recipes/student.py teacher=<ckpt>    # 2 ranks, each its own env.num_envs camera envs

As Extreme Parkour (EP, ``rsl_rl/runners/on_policy_runner.py``, ``learn_vision``): the
student acts on the camera envs (noisy depth from the train-mode pipeline, noisy
proprio), the frozen teacher labels the same states deterministically from its
privileged observations, and each iteration takes one Adam step (lr 1e-3; the depth CNN
1e-4, ``algo.image_lr``) on action
MSE + yaw MSE (+ the MoE load-balancing loss) over the iteration's segment, the GRU
unrolled over it from the state the collector carried over, restarting at episode
starts. For its first ``algo.teacher_act_iterations`` iterations the teacher's action
steps the envs (the student still runs and is trained on the same states): EP's
``learn_vision`` steps ``actions_teacher`` while ``it < num_pretrain_iter``, so that
early on the robots stay on course and the headings within the yaw head's reach.

Each iteration logs the yaw head's error on its segment before the update that uses
it (frames no gradient step has seen: held out for the weights that predicted them),
``yaw_heldout/student_mse``, beside that of predicting zero, ``yaw_heldout/zero_mse``.

The run directory receives ``checkpoints/last.pt``, the resumable checkpoint (optimizer
and random state, and the teacher's weights, so that a resumed run needs no teacher
file), and beside it ``checkpoints/student.pt``, the weights-only student (the
deployable part, :func:`~parkour_torchrl.utils.weights_only`: 49 of 133 MB at the defaults),
both every ``checkpoint.every`` iterations and at the run's end, plus
``checkpoints/iter_<n>.pt`` every ``checkpoint.snapshot_every``; the CSV scalars, the W&B offline run and
``learning_curves.png``. Resume and bad input behave as in ``recipes/ppo_teacher.py``;
Ctrl-C keeps the last checkpoint written. A missing, corrupt or non-teacher teacher
checkpoint is refused, naming it, before any env is built.

Under ``torchrun`` each rank steps its own ``env.num_envs`` camera envs (per rank)
from its own seed, the DAgger gradient is averaged over the ranks before its clip,
and rank 0 alone logs, plots and checkpoints, as in ``recipes/ppo_teacher.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from tqdm import tqdm

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import CheckpointError, ConfigError
from parkour_torchrl.eval import plot_run_curves
from parkour_torchrl.eval.curves import STUDENT_PANELS
from parkour_torchrl.modules.student import (
    DAggerPolicy,
    StudentModel,
    load_teacher_checkpoint,
    make_teacher_labeler,
    student_env_transforms,
)
from parkour_torchrl.modules.teacher import TeacherModel
from parkour_torchrl.objectives import DAggerLoss, dagger_update, depth_code_metrics
from parkour_torchrl.configs import STUDENT_SECTIONS, register_configs
from parkour_torchrl.utils.hydra_app import register_recipe_help, sweep_job
from parkour_torchrl.utils import (
    check_student_config,
    close_loggers,
    curriculum_metrics,
    load_checkpoint,
    log_metrics,
    make_loggers,
    REFERENCE_TEACHER,
    make_training_checkpoint,
    newest_teacher_checkpoint,
    register_resolvers,
    resolve_device,
    restore_random_state,
    restore_training_checkpoint,
    rollout_metrics,
    run_recipe,
    save_checkpoint,
    stop_report,
    time_budget_left,
    time_budget_spent,
    weights_only,
)
from parkour_torchrl.utils.distributed import (
    DEFAULT_TIMEOUT_S,
    broadcast_module,
    destroy_distributed,
    init_distributed,
    main_rank_decides,
    on_main_rank,
    rank_seed,
)
from parkour_torchrl.utils.imports import import_modules
from parkour_torchrl.utils.allocator import keep_freed_memory
from parkour_torchrl.utils.threads import intra_op_threads
from parkour_torchrl.utils.recipe_main import hydra_overrides_for_rank
from parkour_torchrl.utils.resume import apply_changed_learning_rates, check_resume_checkpoint, resume_on_ranks
from parkour_torchrl.utils.training_loop import (
    check_finite_training,
    claims_run_dir,
    reduce_over_ranks,
    save_on_main_rank,
)

register_resolvers()  # conf/student.yaml's hydra.run.dir continues a resumed run in its folder
register_configs()  # the dataclass defaults conf/'s YAML builds on (parkour_torchrl/configs.py)


def teacher_of_student_checkpoint(checkpoint: dict[str, Any], path: str | Path) -> TeacherModel:
    """The teacher a student checkpoint of this recipe stored (its config and weights)."""
    extra = checkpoint.get("extra") or {}
    if "teacher_config" not in extra or "teacher_model" not in extra:
        raise CheckpointError(f"{path} is not a student checkpoint of recipes/student.py: it stores no teacher")
    teacher = TeacherModel.from_config(extra["teacher_config"])
    teacher.load_state_dict(extra["teacher_model"])
    return teacher


def heldout_yaw_metrics(batch: Any) -> dict[str, float]:
    """The yaw head's MSE to the heading on a segment collected before any update used it, and predicting zero's.

    The estimates are those the student wrote while it collected the segment (the GRU
    stepping as it acts), with the weights the segment is then trained on: the frames
    are held out for them.
    """
    from parkour_torchrl import layout
    from parkour_torchrl.modules.student import YAW_ESTIMATE_KEY

    heading = batch.get(layout.HEADING_KEY).float()
    estimate = batch.get(YAW_ESTIMATE_KEY).float()
    return {"yaw_heldout/student_mse": float((estimate - heading).pow(2).mean()),
            "yaw_heldout/zero_mse": float(heading.pow(2).mean())}


def save_student_checkpoints(ctx: Any, env: Any, iteration: int, ckpt_dir: Path, snapshot_every: int,
                             **checkpoint: Any) -> None:
    """``last.pt`` (resumable; ``iter_<n>.pt`` every ``snapshot_every``) and the weights-only ``student.pt``."""
    save_on_main_rank(ctx, env, iteration, ckpt_dir, snapshot_every, **checkpoint)
    if ctx.is_main:
        light = make_training_checkpoint(iteration=iteration, model=checkpoint["model"], optimizers={},
                                         config=checkpoint.get("config"), extra=checkpoint.get("extra"))
        save_checkpoint(weights_only(light), ckpt_dir / "student.pt")


@claims_run_dir  # one run per folder: another run's folder, or one in use, is refused
def train(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Runs the DAgger student described by ``cfg``; returns the per-iteration metrics and how the run ended."""
    import_modules(cfg.get("imports"))  # the user's terrain types register themselves on import
    snapshot_every = check_student_config(cfg)["checkpoint"].snapshot_cadence  # checked before anything is built
    distributed = cfg.get("distributed") or {}
    ctx, device = init_distributed(resolve_device(cfg.device), distributed.get("timeout_s", DEFAULT_TIMEOUT_S))
    verify_every = distributed.get("verify_every")
    run_dir = Path(run_dir)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    keep_freed_memory()  # the iteration's large tensors reuse freed memory, without page faults
    # the update's CNN and GRU matmuls are the iteration while the simulation is idle (as recipes/ppo_teacher.py)
    update_threads = cfg.get("update_threads") if device.type == "cpu" else None
    torch.manual_seed(cfg.seed)
    algo = cfg.algo
    checkpoint = load_checkpoint(cfg.resume) if cfg.resume else None
    if checkpoint is not None:
        if checkpoint.get("model_config", {}).get("kind") != "student":
            raise CheckpointError(f"{cfg.resume} is not a student checkpoint of recipes/student.py")
        check_resume_checkpoint(checkpoint, cfg.resume, cfg, "student", ("student.hidden_size", "noise", "depth_mode"))
        saved_image_lr = ((checkpoint.get("config") or {}).get("algo") or {}).get("image_lr")
        if (saved_image_lr is None) != (algo.get("image_lr") is None):  # one optimizer group or two
            raise ConfigError(f"{cfg.resume} was trained with algo.image_lr={saved_image_lr}, not "
                              f"algo.image_lr={algo.get('image_lr')}: a resumed run keeps one learning rate for the "
                              f"whole student or a second one for its CNN (change the value, not whether it is set)")
        saved_teacher = (checkpoint.get("config") or {}).get("teacher")
        if cfg.teacher != saved_teacher:
            raise ConfigError(f"teacher={cfg.teacher} but {cfg.resume} was distilled from {saved_teacher}, which "
                              f"it stores; a resumed run keeps its teacher (start a new run for another)")
        checkpoint, complete = resume_on_ranks(checkpoint, cfg.resume, run_dir, cfg.exp_name,
                                               algo.max_iterations, ctx)
        if complete:
            destroy_distributed(ctx)
            return {"history": [], "run_dir": run_dir, "start_iteration": checkpoint["iteration"] + 1,
                    "stopped": "complete"}
        teacher = teacher_of_student_checkpoint(checkpoint, cfg.resume)
    else:
        # The teacher first: a missing, corrupt or non-teacher checkpoint fails before the (slow) env is built.
        # Rank 0 picks the newest one, so that every rank distils the same teacher.
        given = bool(cfg.teacher)
        teacher_path = Path(cfg.teacher) if given else on_main_rank(newest_teacher_checkpoint)
        teacher = load_teacher_checkpoint(teacher_path)
        cfg.teacher = str(teacher_path)  # the saved config names the teacher actually used
        if ctx.is_main and not given and teacher_path.resolve() == REFERENCE_TEACHER.resolve():
            print(f"teacher: none given (teacher=) and none trained under outputs/ppo_teacher: distilling the "
                  f"committed reference CPU teacher {teacher_path} ({teacher.name}; docs/cpu_training.md)")
        elif ctx.is_main:
            print(f"teacher: {teacher_path} ({teacher.name})")
    teacher = teacher.to(device)
    student = StudentModel.from_teacher(teacher, hidden_size=cfg.student.hidden_size,
                                        yaw_threshold=cfg.student.yaw_threshold)
    broadcast_module(student)  # rank 0's initial weights on every rank (no-op alone)
    seed = rank_seed(cfg.seed, ctx.rank)  # rank 0 (and a single process) keeps cfg.seed
    if ctx.rank:
        torch.manual_seed(seed)  # the rank's own draws
    env_kwargs = {k: v for k, v in cfg.env.items() if k != "name"}
    env = TransformedEnv(
        ParkourEnv(device=device, seed=seed, **env_kwargs),
        student_env_transforms(student, noise=cfg.noise, depth_mode=cfg.depth_mode, depth_seed=seed),
    )
    labeler = make_teacher_labeler(teacher, physics=cfg.teacher_physics)
    teacher_act_iterations = algo.get("teacher_act_iterations") or 0
    acting = DAggerPolicy(student.policy, labeler)  # the student acts unless told (below)
    loss = DAggerLoss(student.policy, labeler, action_coeff=algo.action_coeff, yaw_coeff=algo.yaw_coeff,
                      aux_coeff=algo.aux_coeff, loss_function=algo.loss_function)
    # fused: one kernel for all parameters (see recipes/ppo_teacher.py, make_optimizers)
    optimizers = {"dagger": torch.optim.Adam(student.parameter_groups(algo.get("image_lr")), lr=algo.lr,
                                             fused=True)}

    start = 0
    if checkpoint is not None:
        start = restore_training_checkpoint(checkpoint, model=student, optimizers=optimizers, env=env,
                                            path=cfg.resume)
        for line in apply_changed_learning_rates(optimizers, checkpoint, cfg,
                                                 {"dagger": "algo.lr", "dagger/image": "algo.image_lr"}):
            if ctx.is_main:
                print(line)
    frames_per_batch = cfg.env.num_envs * algo.steps_per_env
    remaining = algo.max_iterations - start
    plain_cfg = OmegaConf.to_container(cfg, resolve=True)
    teacher_extra = {"teacher_config": dict(teacher.config),
                     "teacher_model": {k: v.detach().cpu() for k, v in teacher.state_dict().items()}}
    loggers = make_loggers(cfg.logger.kind, run_dir, exp_name=cfg.exp_name, wandb_mode=cfg.logger.mode,
                           wandb_project=cfg.logger.project, config=plain_cfg) if ctx.is_main else []
    history: list[dict[str, float]] = []
    ckpt_dir = run_dir / "checkpoints"
    stopped = "done"
    # The collector keeps the env's last tensordict between batches, the GRU state in
    # it: each segment starts from the state the previous one ended with (detached).
    acting.teacher_acts = start < teacher_act_iterations
    collector = Collector(
        env, acting, frames_per_batch=frames_per_batch, total_frames=frames_per_batch * remaining,
        device=device, auto_register_policy_transforms=False,
    )
    if checkpoint is not None:  # after the collector's env reset (see restore_random_state)
        restore_random_state(checkpoint, env)
    bar = tqdm(range(start, algo.max_iterations), desc="student", dynamic_ncols=True, disable=not ctx.is_main)
    try:
        t_start = t_collect = time.perf_counter()
        for it, batch in zip(bar, collector):
            collect_s = time.perf_counter() - t_collect
            t_train = time.perf_counter()
            heldout = heldout_yaw_metrics(batch)  # before the update trains on these frames
            with intra_op_threads(update_threads):  # the simulation is idle while the update runs
                metrics = {f"train/{k}": v for k, v in dagger_update(
                    batch, loss, optimizers["dagger"], max_grad_norm=algo.max_grad_norm,
                    distributed=ctx.enabled).items()}
            train_s = time.perf_counter() - t_train
            metrics["train/teacher_acts"] = float(acting.teacher_acts)
            metrics.update(heldout)
            metrics.update(depth_code_metrics(batch))
            metrics.update(rollout_metrics(batch))
            metrics.update(curriculum_metrics(env))
            metrics["time/collect_steps_per_s"] = frames_per_batch / collect_s
            metrics["time/steps_per_s"] = frames_per_batch / (collect_s + train_s)
            metrics["time/train_s"] = train_s
            metrics["time/env_steps"] = float(frames_per_batch * ctx.world_size * (it + 1))
            metrics = reduce_over_ranks(metrics, student, ctx, it, verify_every)
            check_finite_training(metrics, it)  # reduced over the ranks: all stop together, before a log or a save
            log_metrics(loggers, metrics, step=it)
            history.append(metrics)
            bar.set_postfix(action=f"{metrics['train/loss_action']:.4f}", yaw=f"{metrics['train/loss_yaw']:.4f}",
                            steps_s=f"{metrics['time/steps_per_s']:.0f}",
                            **time_budget_left(t_start, algo.get("max_minutes")))

            out_of_time = main_rank_decides(time_budget_spent(t_start, algo.get("max_minutes")))  # one clock for all ranks
            if (it + 1) % cfg.checkpoint.every == 0 or it + 1 == algo.max_iterations or out_of_time:
                save_student_checkpoints(ctx, env, it, ckpt_dir, snapshot_every, model=student,
                                         optimizers=optimizers, config=plain_cfg, extra=teacher_extra)
            if out_of_time:
                stopped = "time_limit"
                break
            acting.teacher_acts = it + 1 < teacher_act_iterations  # the next iteration's collection
            t_collect = time.perf_counter()
    except KeyboardInterrupt:
        # The iteration in progress is dropped: last.pt holds the last one written (the
        # checkpoint.every cadence); the weights may be mid-step, so nothing is saved now.
        stopped = "interrupted"
    finally:
        bar.close()
        collector.shutdown()
        close_loggers(loggers)
        env.close()
        if ctx.is_main:
            plot_run_curves(run_dir, cfg.exp_name, panels=STUDENT_PANELS,
                            title=f"DAgger student ({teacher.name} teacher)")
    destroy_distributed(ctx)
    report = stop_report("student", stopped, completed=start + len(history), this_run=len(history),
                         checkpoint_dir=ckpt_dir, run_dir=run_dir, max_minutes=algo.get("max_minutes"),
                         world_size=ctx.world_size)
    if report and ctx.is_main:
        print(report)
    return {"history": history, "run_dir": run_dir, "start_iteration": start, "stopped": stopped,
            "teacher": cfg.teacher}


register_recipe_help(__doc__, STUDENT_SECTIONS)  # its --help (conf/hydra/help/recipe.yaml)


@hydra.main(config_path="../conf", config_name="student", version_base="1.3")
@sweep_job  # under -m, bad input fails its own job and the sweep goes on
def main(cfg: DictConfig) -> None:
    run_recipe("student", train, cfg)


if __name__ == "__main__":
    sys.argv += hydra_overrides_for_rank()  # torchrun's ranks other than 0 make no run folder
    main()
