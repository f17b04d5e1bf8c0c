"""Times one PPO update of the teacher recipe against rsl_rl's ``PPO.update`` on the same batch.

The batch is the recipe's: the real ``ParkourEnv`` of a ``conf/env`` file with the
teacher's transforms, collected by the recipe's policy (``conf/model``) for
``num_envs x steps_per_env`` frames and annotated by the recipe's GAE, so every key
and shape is what ``recipes/ppo_teacher.py`` feeds :func:`~parkour_torchrl.objectives.ppo_update`.

What is timed, each repeat on a fresh copy of that batch with the same networks:

* ``ours update``: :func:`~parkour_torchrl.objectives.ppo_update` with the recipe's
  :class:`~parkour_torchrl.objectives.TeacherPPOLoss` (MoE aux, ROA, velocity
  estimator), its three optimizers and the adaptive-KL learning rate;
* ``ours iteration`` (``--iteration``): the recipe's whole training step, that is GAE,
  ``ppo_update``, the ROA history update (every ``history_update_every`` iterations, so
  its time divided by that) and ``rollout_metrics``: what the recipe times as
  ``train_s``; the collection is not in it (``python -m parkour_torchrl.benchmarks.envs``
  times that);
* ``rsl_rl update`` and, with ``--iteration``, ``rsl_rl iteration`` (its
  ``compute_returns`` then ``update``): ``rsl_rl.algorithms.PPO.update`` (rsl-rl-lib) on a ``RolloutStorage``
  filled with the same batch: the actor an ``MLPModel`` on the same 591-wide actor input
  (the batch's ``actor_input``), the critic an ``MLPModel`` on the same 220-wide critic
  input, the same epochs, minibatches, clip, coefficients, adaptive KL and gradient clip.
  rsl_rl has no sparse MoE: for ``--model moe`` its actor is the MLP of the same active
  parameter count (``mlp_large``, paper Table I), for an ``mlp_*`` model the same MLP.
  Pass ``--rsl-hidden`` to choose other widths.

rsl_rl is optional: install it beside the pinned CPU torch without its dependencies
(``pip install --no-deps rsl-rl-lib tensorboard``; its package imports
``torch.utils.tensorboard``), then check ``pip show torch``. Without it the script times
our side only and says so.

    python scripts/ppo_iteration_benchmark.py                       # moe, small.yaml, 5 repeats
    python scripts/ppo_iteration_benchmark.py --model mlp_large --iteration --repeats 7
    python scripts/ppo_iteration_benchmark.py --batch-cache /tmp/moe.pt  # collect once, reuse after
    python scripts/ppo_iteration_benchmark.py --profile             # cProfile of our update, top 30

The cases take turns, repeat by repeat. It prints min / median / max seconds per case,
wall-clock and the process's CPU time (the steadier one on a shared machine), and the
ratios of the medians (ours / rsl_rl); one intra-op thread by default, as the recipe's
``torch_threads``. The loss is at iteration 0 unless ``--at-iteration`` says otherwise:
before ``algo.roa_start`` the ROA term costs nothing.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

try:  # optional: the comparison needs it, our own timing does not
    from rsl_rl.algorithms import PPO as RslPPO
    from rsl_rl.models import MLPModel as RslMLPModel
    from rsl_rl.storage import RolloutStorage as RslRolloutStorage
except ImportError as error:  # pragma: no cover - depends on the environment
    RslPPO = RslMLPModel = RslRolloutStorage = None
    _RSL_IMPORT_ERROR: ImportError | None = error
else:
    _RSL_IMPORT_ERROR = None


def load_recipe() -> Any:
    """``recipes/ppo_teacher.py`` as a module (for its optimizers), as its tests load it."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ppo_teacher_recipe", ROOT / "recipes" / "ppo_teacher.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_recipe_config(model: str, env: str, overrides: list[str]) -> Any:
    """The recipe's Hydra configuration for ``model`` and ``env`` (plus ``key=value`` overrides)."""
    from hydra import compose, initialize_config_dir

    from parkour_torchrl.configs import register_configs

    register_configs()  # the dataclass defaults conf/'s YAML builds on

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="ppo_teacher", overrides=[f"model={model}", f"env={env}", *overrides])


def collect_recipe_batch(cfg: Any) -> tuple[Any, Any, Any]:
    """One collected, GAE-annotated batch of the recipe (``[num_envs, steps]``), its model and GAE.

    Built as ``recipes/ppo_teacher.py`` builds them: same seed, env, transforms, policy and collector.
    """
    from torchrl.collectors import Collector
    from torchrl.envs import TransformedEnv
    from torchrl.objectives.value import GAE

    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms

    torch.manual_seed(cfg.seed)
    algo = cfg.algo
    model_kwargs = {k: v for k, v in cfg.model.items() if k != "name"}
    model = TeacherModel(cfg.model.name, init_action_std=algo.init_action_std, **model_kwargs)
    env_kwargs = {k: v for k, v in cfg.env.items() if k != "name"}
    env = TransformedEnv(ParkourEnv(device="cpu", seed=cfg.seed, **env_kwargs), teacher_env_transforms(noise=cfg.noise))
    frames = cfg.env.num_envs * algo.steps_per_env
    collector = Collector(env, model.policy, frames_per_batch=frames, total_frames=frames,
                          auto_register_policy_transforms=False)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
        env.close()
    gae = GAE(gamma=algo.gamma, lmbda=algo.lmbda, value_network=model.critic, average_gae=False)
    with torch.no_grad():
        gae(batch)
    return model, batch, gae


def load_or_collect(cfg: Any, cache: Path | None) -> tuple[Any, Any, Any]:
    """:func:`collect_recipe_batch`, or its result saved in ``cache`` by an earlier run of the same config."""
    from omegaconf import OmegaConf
    from torchrl.objectives.value import GAE

    from parkour_torchrl.modules.teacher import TeacherModel

    key = OmegaConf.to_container(cfg, resolve=False)
    if cache is not None and cache.exists():
        saved = torch.load(cache, weights_only=False)
        if saved["config"] == key:
            model = TeacherModel.from_config(saved["model_config"])
            model.load_state_dict(saved["model_state"])
            gae = GAE(gamma=cfg.algo.gamma, lmbda=cfg.algo.lmbda, value_network=model.critic, average_gae=False)
            return model, saved["batch"], gae
        print(f"{cache} holds another configuration's batch: collecting anew")
    model, batch, gae = collect_recipe_batch(cfg)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"config": key, "model_config": model.config, "model_state": model.state_dict(), "batch": batch},
                   cache)
    return model, batch, gae


class OurUpdate:
    """The recipe's loss, optimizers and adaptive lr around a copy of ``model``; ``run(batch)`` is one update."""

    def __init__(self, cfg: Any, model: Any) -> None:
        from parkour_torchrl.objectives import AdaptiveKLLearningRate, HistoryEncoderLoss, TeacherPPOLoss

        algo = cfg.algo
        self.algo = algo
        self.model = copy.deepcopy(model)
        m = self.model
        self.loss = TeacherPPOLoss(
            m.policy, m.critic, history_encoder=m.history_encoder, velocity_estimator=m.velocity_estimator,
            roa_max_coeff=algo.roa_max_coeff, roa_start=algo.roa_start, roa_ramp=algo.roa_ramp,
            clip_epsilon=algo.clip_epsilon, entropy_coeff=algo.entropy_coeff, critic_coeff=algo.critic_coeff,
        )
        self.history_loss = HistoryEncoderLoss(m.physics_encoder, m.history_encoder)
        optimizers = load_recipe().make_optimizers(m, algo)
        self.optimizer, self.velocity_optimizer = optimizers["ppo"], optimizers["velocity"]
        self.history_optimizer = optimizers["history"]
        self.kl_lr = (AdaptiveKLLearningRate(self.optimizer, target_kl=algo.target_kl, min_lr=algo.min_lr,
                                             max_lr=algo.max_lr) if algo.adaptive_kl else None)

    def update(self, flat: Any) -> dict[str, float]:
        from parkour_torchrl.objectives import ppo_update

        a = self.algo
        return ppo_update(flat, self.loss, self.optimizer, epochs=a.epochs, num_minibatches=a.num_minibatches,
                          max_grad_norm=a.max_grad_norm, kl_lr=self.kl_lr,
                          extra_optimizers={"velocity": self.velocity_optimizer})

    def history_update(self, flat: Any) -> dict[str, float]:
        from parkour_torchrl.objectives import history_encoder_update

        a = self.algo
        return history_encoder_update(flat, self.history_loss, self.history_optimizer, epochs=a.epochs,
                                      num_minibatches=a.num_minibatches, max_grad_norm=a.max_grad_norm)


class RslUpdate:
    """rsl_rl's PPO on a ``RolloutStorage`` holding the recipe's batch; ``run()`` is one ``PPO.update``."""

    def __init__(self, cfg: Any, batch: Any, critic_concat: Any, actor_hidden: list[int],
                 critic_hidden: list[int]) -> None:
        if RslPPO is None:
            raise RuntimeError(f"rsl_rl is not importable ({_RSL_IMPORT_ERROR}); "
                               "pip install --no-deps rsl-rl-lib tensorboard")
        from tensordict import TensorDict

        from parkour_torchrl.modules.teacher import ACTOR_INPUT_KEY, CRITIC_INPUT_KEY

        algo = cfg.algo
        steps, envs = batch.shape[1], batch.shape[0]  # the collector's batch is [envs, steps]
        batch = batch.clone()
        with torch.no_grad():
            critic_concat(batch)  # the critic's input is not kept at collection
        time_major = batch.transpose(0, 1)  # rsl_rl stores [steps, envs]
        obs = TensorDict({"policy": time_major[ACTOR_INPUT_KEY][0], "critic": time_major[CRITIC_INPUT_KEY][0]},
                         batch_size=[envs])
        groups = {"actor": ["policy"], "critic": ["critic"]}
        actor = RslMLPModel(obs, groups, "actor", batch["action"].shape[-1], hidden_dims=actor_hidden,
                            activation="elu",
                            distribution_cfg={"class_name": "GaussianDistribution",
                                              "init_std": float(algo.init_action_std)})
        critic = RslMLPModel(obs, groups, "critic", 1, hidden_dims=critic_hidden, activation="elu")
        storage = RslRolloutStorage("rl", envs, steps, obs, [batch["action"].shape[-1]], "cpu")
        storage.observations["policy"].copy_(time_major[ACTOR_INPUT_KEY])
        storage.observations["critic"].copy_(time_major[CRITIC_INPUT_KEY])
        storage.actions.copy_(time_major["action"])
        storage.values.copy_(time_major["state_value"])
        storage.returns.copy_(time_major["value_target"])
        storage.advantages.copy_(time_major["advantage"])
        storage.actions_log_prob.copy_(time_major["action_log_prob"].reshape(steps, envs, 1))
        storage.distribution_params = (time_major["loc"].clone(), time_major["scale"].clone())
        storage.rewards.copy_(time_major["next", "reward"])
        storage.dones.copy_(time_major["next", "done"])
        storage.step = steps
        last = batch["next"][:, -1].clone()
        with torch.no_grad():
            critic_concat(last)
        # what rsl_rl's compute_returns bootstraps from: the observation after the last step
        self.last_obs = TensorDict({"critic": last[CRITIC_INPUT_KEY]}, batch_size=[envs])
        self.ppo = RslPPO(actor, critic, storage, num_learning_epochs=algo.epochs,
                          num_mini_batches=algo.num_minibatches, clip_param=algo.clip_epsilon,
                          gamma=algo.gamma, lam=algo.lmbda, value_loss_coef=algo.critic_coeff,
                          entropy_coef=algo.entropy_coeff, learning_rate=algo.lr,
                          max_grad_norm=algo.max_grad_norm, use_clipped_value_loss=True,
                          schedule="adaptive" if algo.adaptive_kl else "fixed", desired_kl=algo.target_kl)
        # as rsl_rl's compute_returns leaves them: normalised once over the batch
        adv = storage.advantages
        storage.advantages = (adv - adv.mean()) / (adv.std() + 1e-8)
        self.state = copy.deepcopy({"actor": actor.state_dict(), "critic": critic.state_dict(),
                                    "optimizer": self.ppo.optimizer.state_dict()})

    def reset(self) -> None:
        """Back to the initial networks and optimizer, so that every repeat does the same work."""
        self.ppo.actor.load_state_dict(self.state["actor"])
        self.ppo.critic.load_state_dict(self.state["critic"])
        self.ppo.optimizer.load_state_dict(self.state["optimizer"])
        self.ppo.learning_rate = self.ppo.optimizer.param_groups[0]["lr"]

    def update(self) -> Any:
        return self.ppo.update()

    def iteration(self) -> Any:
        """rsl_rl's training step of an iteration: ``compute_returns`` (GAE) and ``update``."""
        self.ppo.compute_returns(self.last_obs)
        return self.ppo.update()


def time_interleaved(cases: dict[str, tuple[Callable[[], Any], Callable[[Any], Any]]], repeats: int,
                     warmup: int) -> dict[str, dict[str, list[float]]]:
    """Wall and CPU seconds of ``fn(setup())`` per repeat for each ``name: (setup, fn)`` (``setup`` untimed).

    The cases take turns (A B A B ...), after ``warmup`` untimed rounds, so that a
    machine whose speed drifts (a shared one) slows every case alike. The process's
    CPU time is the steadier figure on a loaded machine: time spent waiting for a core
    that another process holds is not in it.
    """
    times: dict[str, dict[str, list[float]]] = {name: {"wall": [], "cpu": []} for name in cases}
    for i in range(warmup + repeats):
        for name, (setup, fn) in cases.items():
            arg = setup()
            w0, c0 = time.perf_counter(), time.process_time()
            fn(arg)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            if i >= warmup:
                times[name]["wall"].append(wall)
                times[name]["cpu"].append(cpu)
    return times


def summary(name: str, times: dict[str, list[float]], frames: int) -> str:
    parts = []
    for clock in ("wall", "cpu"):
        t = times[clock]
        parts.append(f"{clock} min {min(t):.3f} median {statistics.median(t):.3f} max {max(t):.3f} s")
    return f"{name:<17} " + " | ".join(parts) + f"  ({frames / statistics.median(times['wall']):,.0f} frames/s wall)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="moe", help="conf/model name (default moe)")
    parser.add_argument("--env", default="small", help="conf/env name (default small: 128 envs x 24 steps)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (the recipe's default 1)")
    parser.add_argument("--iteration", action="store_true",
                        help="also time the recipe's whole training step (GAE, update, history update, metrics)")
    parser.add_argument("--at-iteration", type=int, default=0,
                        help="the PPO iteration the loss is set to: from roa_start (2000) on, the ROA term runs "
                             "the history encoder (default 0, as every small CPU run)")
    parser.add_argument("--rsl-hidden", type=int, nargs="+", default=None,
                        help="rsl_rl actor widths (default: the model's MLP, mlp_large for moe)")
    parser.add_argument("--no-rsl", action="store_true", help="time our side only")
    parser.add_argument("--profile", action="store_true", help="cProfile our update once and print the top 30")
    parser.add_argument("--batch-cache", type=Path, default=None,
                        help="load the collected batch and its model from this file, or collect and save it there "
                             "(keeps repeated runs off the simulator)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the recipe config (algo.epochs=5 ...)")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    cfg = load_recipe_config(args.model, args.env, args.overrides)
    t0 = time.perf_counter()
    model, batch, gae = load_or_collect(cfg, args.batch_cache)
    frames = batch.numel()
    print(f"batch {tuple(batch.batch_size)} ({frames} frames) of env={args.env} model={args.model}, "
          f"collected in {time.perf_counter() - t0:.1f} s; {cfg.algo.epochs} epochs x {cfg.algo.num_minibatches} "
          f"minibatches; torch {torch.__version__}, {torch.get_num_threads()} thread(s)")
    ours = OurUpdate(cfg, model)
    ours.loss.set_iteration(args.at_iteration)
    initial = copy.deepcopy(ours.model.state_dict())

    def fresh_flat():
        ours.model.load_state_dict(initial)
        return batch.reshape(-1).clone()

    if args.profile:
        import cProfile
        import pstats

        flat = fresh_flat()
        ours.update(flat)  # warm-up
        profiler = cProfile.Profile()
        flat = fresh_flat()
        profiler.enable()
        ours.update(flat)
        profiler.disable()
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(30)
        pstats.Stats(profiler).sort_stats("tottime").print_stats(30)
        return 0

    cases: dict[str, tuple[Callable[[], Any], Callable[[Any], Any]]] = {"ours update": (fresh_flat, ours.update)}
    every = cfg.algo.history_update_every
    if args.iteration:
        from parkour_torchrl.utils import rollout_metrics

        def fresh_batch():
            ours.model.load_state_dict(initial)
            return batch.clone()

        def iteration(fresh):
            with torch.no_grad():
                gae(fresh)
            ours.update(fresh.reshape(-1))
            rollout_metrics(fresh)

        cases["ours iteration"] = (fresh_batch, iteration)
        cases["ours history"] = (fresh_flat, ours.history_update)
    if not args.no_rsl:
        if RslPPO is None:
            print(f"rsl_rl not importable ({_RSL_IMPORT_ERROR}): timing our side only. "
                  "pip install --no-deps rsl-rl-lib tensorboard, then check pip show torch")
        else:
            from parkour_torchrl.modules.actors import MLP_HIDDEN

            hidden = args.rsl_hidden or list(MLP_HIDDEN.get(args.model, MLP_HIDDEN["mlp_large"]))
            rsl = RslUpdate(cfg, batch, model.critic[0], hidden, [512, 256, 128])
            print(f"rsl_rl: actor MLP {hidden} on the 591-wide actor input, critic [512, 256, 128] on 220")
            cases["rsl_rl update"] = (rsl.reset, lambda _: rsl.update())
            if args.iteration:
                cases["rsl_rl iteration"] = (rsl.reset, lambda _: rsl.iteration())
    results = time_interleaved(cases, args.repeats, args.warmup)
    if args.iteration:
        # the recipe runs the ROA history update every history_update_every iterations
        history = results.pop("ours history")
        for clock, ts in results["ours iteration"].items():
            results["ours iteration"][clock] = [t + h / every for t, h in zip(ts, history[clock])]
    for name, times in results.items():
        print(summary(name, times, frames))
    for what in ("update", "iteration"):
        ours_t, rsl_t = results.get(f"ours {what}"), results.get(f"rsl_rl {what}")
        if ours_t and rsl_t:
            ratios = [f"{clock} {statistics.median(ours_t[clock]) / statistics.median(rsl_t[clock]):.3f}"
                      for clock in ("wall", "cpu")]
            print(f"ratio ours {what} / rsl_rl {what} (medians): " + ", ".join(ratios))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
