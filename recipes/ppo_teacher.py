"""Phase 1: train the privileged parkour teacher with PPO.

    python recipes/ppo_teacher.py model=moe                       # small CPU run
    python recipes/ppo_teacher.py model=mlp_large env.num_envs=16 algo.max_iterations=2 logger=csv
    python recipes/ppo_teacher.py model=moe env=paper device=cuda  # paper scale
    python recipes/ppo_teacher.py resume=outputs/.../checkpoints/last.pt algo.max_iterations=300
    torchrun --nproc_per_node=2 recipes/ppo_teacher.py model=moe  # 2 ranks, each its own env.num_envs envs

The run directory (Hydra's ``hydra.run.dir``) receives ``checkpoints/last.pt`` (every
iteration) and ``checkpoints/iter_<n>.pt`` (every ``checkpoint.every``), the CSV
scalars, the W&B offline run and ``learning_curves.png``. A resumed run takes the
checkpoint's configuration (overrides on the command line apply on top) and continues
in the checkpoint's run directory. Ctrl-C stops cleanly after closing the loggers and
drawing the plot; ``last.pt`` holds the last completed iteration. Bad input exits with
one line on stderr and status 2.

Under ``torchrun`` every rank builds its own env of ``env.num_envs`` envs (per rank)
from its own seed, the gradients, advantage statistics and the adaptive learning
rate's KL are averaged over the ranks, and rank 0 alone logs, plots and writes the
checkpoints, which hold every rank's random and curriculum state
(:mod:`parkour_torchrl.utils.distributed`).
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
from torchrl.objectives.value import GAE
from tqdm import tqdm

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.eval import plot_run_curves
from parkour_torchrl.modules.teacher import TeacherModel, make_teacher_model, teacher_env_transforms
from parkour_torchrl.objectives import (
    AdaptiveKLLearningRate,
    HistoryEncoderLoss,
    TeacherPPOLoss,
    annealed_lr,
    history_encoder_update,
    ppo_update,
)
from parkour_torchrl.configs import TEACHER_SECTIONS, register_configs
from parkour_torchrl.utils.hydra_app import register_recipe_help, sweep_job
from parkour_torchrl.utils import (
    check_ppo_teacher_config,
    close_loggers,
    curriculum_metrics,
    load_checkpoint,
    load_model_state,
    log_metrics,
    make_loggers,
    register_resolvers,
    resolve_device,
    restore_random_state,
    restore_training_checkpoint,
    rollout_metrics,
    run_recipe,
    stop_report,
    time_budget_left,
    time_budget_spent,
)
from parkour_torchrl.utils.distributed import (
    DEFAULT_TIMEOUT_S,
    broadcast_module,
    destroy_distributed,
    init_distributed,
    main_rank_decides,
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

register_resolvers()  # conf/ppo_teacher.yaml's hydra.run.dir continues a resumed run in its folder
register_configs()  # the dataclass defaults conf/'s YAML builds on (parkour_torchrl/configs.py)


#: The setting of each optimizer's learning rate: a resume that changes one applies it.
LEARNING_RATES = {"ppo": "algo.lr", "velocity": "algo.velocity_lr", "history": "algo.history_lr"}


def make_optimizers(model: TeacherModel, algo: DictConfig) -> dict[str, torch.optim.Optimizer]:
    """EP's three Adams: actor-critic (its lr adapted to the KL), velocity estimator, history encoder.

    Args:
        model: the teacher's networks.
        algo: the ``algo`` section of the config (``lr``, ``velocity_lr``, ``history_lr``).

    Returns:
        ``{"ppo": ..., "velocity": ..., "history": ...}``, the names the checkpoint stores them under.
    """
    # fused: one kernel for all of a group's parameters. torch's default Adam on CPU
    # loops over them in Python, ~10 kernels each: 25 ms a step for the MoE teacher's
    # actor-critic, 0.5 s of a 3 s update; fused 2.8 ms, the same update to 2e-8
    # (measured 2026-12-17). A run resumed from a checkpoint of the unfused Adam takes
    # its setting back (torch's load_state_dict restores the group's "fused").
    return {
        "ppo": torch.optim.Adam(model.actor_critic_parameters(), lr=algo.lr, fused=True),
        "velocity": torch.optim.Adam(model.velocity_estimator.parameters(), lr=algo.velocity_lr, fused=True),
        "history": torch.optim.Adam(model.history_encoder.parameters(), lr=algo.history_lr, fused=True),
    }


@claims_run_dir  # one run per folder: another run's folder, or one in use, is refused
def train(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Runs the PPO teacher described by ``cfg``; returns the per-iteration metrics and how the run ended."""
    import_modules(cfg.get("imports"))  # the user's terrain types register themselves on import
    check_ppo_teacher_config(cfg)  # before anything is built
    distributed = cfg.get("distributed") or {}
    ctx, device = init_distributed(resolve_device(cfg.device), distributed.get("timeout_s", DEFAULT_TIMEOUT_S))
    verify_every = distributed.get("verify_every")
    run_dir = Path(run_dir)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)  # small CPU matmuls lose to thread contention
    keep_freed_memory()  # the iteration's large tensors reuse freed memory, without page faults
    update_threads = cfg.get("update_threads") if device.type == "cpu" else None
    torch.manual_seed(cfg.seed)
    algo = cfg.algo
    checkpoint = load_checkpoint(cfg.resume) if cfg.resume else None
    if checkpoint is not None:
        check_resume_checkpoint(checkpoint, cfg.resume, cfg, "ppo_teacher", ("model.name", "model", "noise"))
        checkpoint, complete = resume_on_ranks(checkpoint, cfg.resume, run_dir, cfg.exp_name,
                                               algo.max_iterations, ctx)
        if complete:
            destroy_distributed(ctx)
            return {"history": [], "run_dir": run_dir, "start_iteration": checkpoint["iteration"] + 1,
                    "stopped": "complete"}

    # Networks first: a bad model field, or a checkpoint of another model, fails before the (slow) env is built.
    model = make_teacher_model(OmegaConf.to_container(cfg.model, resolve=True),
                               init_action_std=algo.init_action_std).to(device)
    if checkpoint is not None:
        load_model_state(model, checkpoint, path=cfg.resume)
    broadcast_module(model)  # rank 0's initial weights on every rank (no-op alone)
    seed = rank_seed(cfg.seed, ctx.rank)  # rank 0 (and a single process) keeps cfg.seed
    if ctx.rank:
        torch.manual_seed(seed)  # the rank's own action samples and minibatches
    env_kwargs = {k: v for k, v in cfg.env.items() if k != "name"}
    env = TransformedEnv(
        ParkourEnv(device=device, seed=seed, **env_kwargs), teacher_env_transforms(noise=cfg.noise)
    )

    loss = TeacherPPOLoss(
        model.policy, model.critic,
        history_encoder=model.history_encoder, velocity_estimator=model.velocity_estimator,
        roa_max_coeff=algo.roa_max_coeff, roa_start=algo.roa_start, roa_ramp=algo.roa_ramp,
        clip_epsilon=algo.clip_epsilon, entropy_coeff=algo.entropy_coeff, critic_coeff=algo.critic_coeff,
    )
    gae = GAE(gamma=algo.gamma, lmbda=algo.lmbda, value_network=model.critic, average_gae=False)
    history_loss = HistoryEncoderLoss(model.physics_encoder, model.history_encoder)
    optimizers = make_optimizers(model, algo)
    optimizer, velocity_optimizer, history_optimizer = optimizers["ppo"], optimizers["velocity"], optimizers["history"]
    kl_lr = (
        AdaptiveKLLearningRate(optimizer, target_kl=algo.target_kl, min_lr=algo.min_lr, max_lr=algo.max_lr,
                               distributed=ctx.enabled)
        if algo.adaptive_kl else None
    )

    start = 0
    if checkpoint is not None:
        start = restore_training_checkpoint(checkpoint, model=model, optimizers=optimizers, env=env,
                                            path=cfg.resume)
        for line in apply_changed_learning_rates(optimizers, checkpoint, cfg, LEARNING_RATES):
            if ctx.is_main:
                print(line)
    frames_per_batch = cfg.env.num_envs * algo.steps_per_env
    remaining = algo.max_iterations - start
    plain_cfg = OmegaConf.to_container(cfg, resolve=True)
    loggers = make_loggers(cfg.logger.kind, run_dir, exp_name=cfg.exp_name, wandb_mode=cfg.logger.mode,
                           wandb_project=cfg.logger.project, config=plain_cfg) if ctx.is_main else []
    history: list[dict[str, float]] = []
    ckpt_dir = run_dir / "checkpoints"
    stopped = "done"
    collector = Collector(
        env, model.policy, frames_per_batch=frames_per_batch, total_frames=frames_per_batch * remaining,
        device=device, auto_register_policy_transforms=False,
    )
    if checkpoint is not None:  # after the collector's env reset (see restore_random_state)
        restore_random_state(checkpoint, env)
    delay_from, delay_always = algo.action_delay_from_iteration, bool(cfg.env.get("action_delay", False))
    env.base_env.action_delay = delay_always or (delay_from is not None and start >= delay_from)
    bar = tqdm(range(start, algo.max_iterations), desc="ppo_teacher", dynamic_ncols=True, disable=not ctx.is_main)
    try:
        t_start = t_collect = time.perf_counter()
        for it, batch in zip(bar, collector):
            collect_s = time.perf_counter() - t_collect
            t_train = time.perf_counter()
            loss.set_iteration(it)
            if algo.get("final_lr") is not None:
                for group in optimizer.param_groups:
                    group["lr"] = annealed_lr(algo.lr, algo.final_lr, it, algo.max_iterations)
            with intra_op_threads(update_threads):  # the simulation is idle while the update runs
                with torch.no_grad():
                    gae(batch)
                flat = batch.reshape(-1)
                metrics = {f"train/{k}": v for k, v in ppo_update(
                    flat, loss, optimizer, epochs=algo.epochs, num_minibatches=algo.num_minibatches,
                    max_grad_norm=algo.max_grad_norm, kl_lr=kl_lr,
                    extra_optimizers={"velocity": velocity_optimizer}, distributed=ctx.enabled).items()}
                if it % algo.history_update_every == 0:
                    metrics.update({f"train/{k}": v for k, v in history_encoder_update(
                        flat, history_loss, history_optimizer, epochs=algo.epochs,
                        num_minibatches=algo.num_minibatches, max_grad_norm=algo.max_grad_norm,
                        distributed=ctx.enabled).items()})
            train_s = time.perf_counter() - t_train
            metrics.update(rollout_metrics(batch))
            metrics.update(curriculum_metrics(env))
            metrics["time/collect_steps_per_s"] = frames_per_batch / collect_s
            metrics["time/steps_per_s"] = frames_per_batch / (collect_s + train_s)
            metrics["time/env_steps"] = float(frames_per_batch * ctx.world_size * (it + 1))
            metrics["env/action_delay"] = float(env.base_env.action_delay)  # as this batch was collected
            metrics = reduce_over_ranks(metrics, model, ctx, it, verify_every)
            check_finite_training(metrics, it)  # reduced over the ranks: all stop together, before a log or a save
            log_metrics(loggers, metrics, step=it)
            history.append(metrics)
            bar.set_postfix(steps_s=f"{metrics['time/steps_per_s']:.0f}",
                            ret=f"{metrics.get('episode/return', float('nan')):.2f}",
                            level=f"{metrics.get('terrain/mean_level', float('nan')):.2f}",
                            **time_budget_left(t_start, algo.get("max_minutes")))

            save_on_main_rank(ctx, env, it, ckpt_dir, cfg.checkpoint.every, model=model, optimizers=optimizers,
                              config=plain_cfg)
            # for the next collection (the resumed run sets it from its start iteration above)
            env.base_env.action_delay = delay_always or (delay_from is not None and it + 1 >= delay_from)
            if main_rank_decides(time_budget_spent(t_start, algo.get("max_minutes"))):  # one clock for all ranks
                stopped = "time_limit"
                break
            t_collect = time.perf_counter()
    except KeyboardInterrupt:
        # The iteration in progress is dropped: last.pt holds the last completed one.
        stopped = "interrupted"
    finally:
        bar.close()
        collector.shutdown()
        close_loggers(loggers)
        env.close()
        if ctx.is_main:
            plot_run_curves(run_dir, cfg.exp_name, title=f"PPO teacher ({cfg.model.name})")
    destroy_distributed(ctx)
    report = stop_report("ppo_teacher", stopped, completed=start + len(history), this_run=len(history),
                         checkpoint_dir=ckpt_dir, run_dir=run_dir, max_minutes=algo.get("max_minutes"),
                         world_size=ctx.world_size)
    if report and ctx.is_main:
        print(report)
    return {"history": history, "run_dir": run_dir, "start_iteration": start, "stopped": stopped}


register_recipe_help(__doc__, TEACHER_SECTIONS)  # its --help (conf/hydra/help/recipe.yaml)


@hydra.main(config_path="../conf", config_name="ppo_teacher", version_base="1.3")
@sweep_job  # under -m, bad input fails its own job and the sweep goes on
def main(cfg: DictConfig) -> None:
    run_recipe("ppo_teacher", train, cfg)


if __name__ == "__main__":
    sys.argv += hydra_overrides_for_rank()  # torchrun's ranks other than 0 make no run folder
    main()
