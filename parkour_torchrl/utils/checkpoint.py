"""Checkpoints: atomic writes, RNG state, and model-identity checks.

A training checkpoint is a plain dict saved with :func:`torch.save`. The writer
goes through a temporary file in the same directory and :func:`os.replace`, so a
crash mid-write never leaves a truncated ``last.pt`` behind (torch has no atomic
save of its own); the next save removes what such a crash left (a temporary of a
process that is gone: another live run's is left alone). SIGINT and SIGTERM wait
until the save is done (:func:`~parkour_torchrl.utils.signals.signals_deferred`).

Every tensor of a checkpoint is stored with its CRC-32 (``"checksums"``), which
:func:`load_checkpoint` checks: a file changed after it was written (a few bytes
overwritten inside a tensor load without any error from torch) is refused, naming
the first tensor that differs.

The env state a checkpoint holds (curriculum, noise generators) is found through
``TransformedEnv`` layers down to the base env; a ``SerialEnv`` or ``ParallelEnv``
base stores one curriculum per worker.

A checkpoint of a ``torchrun`` job (written by rank 0) also holds every rank's own
random and env state under ``"ranks"`` (:func:`rank_state`), which
:func:`checkpoint_for_rank` hands back to the same rank on resume.

The global random state is TorchRL's :class:`~torchrl.checkpoint.GlobalRNGState`
(:func:`rng_state`). TorchRL 0.15's ``Checkpoint``, ``CheckpointRotation`` and
``RunCheckpointer`` are not used for the file itself, for what each was checked to do
(``tests/utils/test_torchrl_run_utilities.py``):

* ``Checkpoint.save`` publishes a directory with two renames (the old checkpoint to a
  backup, the new one in place) and removes the backup in a ``finally``: a Ctrl-C
  between them (a ``KeyboardInterrupt`` is not the ``Exception`` its rollback catches)
  left neither checkpoint. :func:`save_checkpoint` is one ``os.replace`` of a file, with
  the signals deferred.
* it calls ``fsync`` on nothing (0 calls counted); :func:`save_checkpoint` syncs the
  file before the rename.
* a tensor payload with a flipped byte loaded without error; these checkpoints hold a
  CRC-32 per tensor and refuse it.
* its format (a folder with a manifest) is not ``torch.save``'s: every existing
  ``last.pt``, ``iter_<n>.pt`` and ``pretrained/teacher_moe_cpu.pt`` is "no checkpoint"
  to ``resolve_checkpoint_path``. ``CheckpointRotation`` keeps the ``keep_last`` newest
  and deletes the rest, where a run keeps every ``iter_<n>.pt``; ``RunCheckpointer.restore``
  sets the random state at once, where a resumed run sets it after the collector's
  first reset, which draws from it (:func:`restore_training_checkpoint`), for the exact
  resume ``tests/recipes/test_ppo_teacher.py`` pins.
"""

from __future__ import annotations

import errno
import os
import pickle
import random
import re
import secrets
import shutil
import zipfile
import zlib
import contextlib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.checkpoint import GlobalRNGState
from torchrl.envs import EnvBase, ParallelEnv, TransformedEnv
from torchrl.envs.batched_envs import BatchedEnvBase

from parkour_torchrl._parallel import worker_env_strings
from parkour_torchrl.errors import CheckpointError, CheckpointNotFoundError, CheckpointWriteError
from parkour_torchrl.utils.signals import signals_deferred

CHECKPOINT_FORMAT_VERSION: int = 1


def save_checkpoint(payload: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Saves ``payload`` to ``path`` atomically (temporary file + ``os.replace``).

    Args:
        payload: the checkpoint dict (tensors, state dicts, plain python values).
        path: the destination; parent directories are created.

    Returns:
        The destination path.

    Raises:
        CheckpointWriteError: (an ``OSError``) the file cannot be written, saying why (the
            disk is full, permission denied); the previous file at ``path`` is left as it was.

    Examples:
        >>> import tempfile, torch
        >>> d = tempfile.mkdtemp()
        >>> p = save_checkpoint({"iteration": 3, "w": torch.ones(2)}, f"{d}/ckpt/last.pt")
        >>> load_checkpoint(p)["iteration"]
        3
    """
    path = Path(path)
    payload = {key: value for key, value in payload.items() if key != CHECKSUMS_KEY}
    payload[CHECKSUMS_KEY] = tensor_checksums(payload)
    with signals_deferred():  # an interrupt inside torch.save leaves its zip writer broken
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise _write_error(path, error) from None
        _remove_stale_temporaries(path)
        # the pid names the writer: the next save removes only temporaries of processes that are gone
        tmp = path.parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(6)}.tmp"
        try:
            # os.open with 0o666 lets the user's umask decide the mode, as for any other
            # file the run writes (tempfile.mkstemp would force 0600).
            with os.fdopen(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), "wb") as f:
                torch.save(payload, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException as error:
            full = isinstance(error, (OSError, RuntimeError)) and _disk_full(path, error)
            if os.path.exists(tmp):
                os.remove(tmp)
            if full or isinstance(error, OSError):
                raise _write_error(path, error, disk_full=full) from None
            raise
    return path


def _disk_full(path: Path, error: BaseException) -> bool:
    # torch's zip writer reports a failed write as a RuntimeError without the errno; the
    # free space, read before the temporary is removed, tells.
    if isinstance(error, OSError) and error.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    try:
        return shutil.disk_usage(path.parent).free < 1 << 20
    except OSError:
        return False


def _write_error(path: Path, error: BaseException, disk_full: bool = False) -> CheckpointWriteError:
    if disk_full:
        why = "the disk is full"
        with contextlib.suppress(OSError):
            why += f" ({shutil.disk_usage(path.parent).free / 2**20:.1f} MiB free on its file system)"
    else:
        why = getattr(error, "strerror", None) or str(error).splitlines()[0]
    return CheckpointWriteError(f"cannot write checkpoint {path}: {why}")


def _remove_stale_temporaries(path: Path) -> None:
    # What a save killed between open and replace left (SIGKILL runs no cleanup); the
    # temporary of another process still writing is its own.
    for stale in path.parent.glob(f".{path.name}.*.tmp"):
        pid = stale.name[len(path.name) + 2:].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and _process_alive(int(pid)):
            continue
        try:
            stale.unlink()
        except FileNotFoundError:
            pass


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except PermissionError:  # alive, another user's
        return True
    except (OSError, OverflowError):  # no such process (or not a pid: an older temporary's random name)
        return False
    return True


#: The checkpoint entry that holds every other entry's tensors' CRC-32.
CHECKSUMS_KEY = "checksums"


def _tensors(value: Any, prefix: str = "") -> Iterator[tuple[str, torch.Tensor]]:
    if isinstance(value, torch.Tensor):
        yield prefix, value
    elif isinstance(value, Mapping):
        for key, item in value.items():
            yield from _tensors(item, f"{prefix}/{key}" if prefix else str(key))
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            yield from _tensors(item, f"{prefix}/{index}")


def tensor_checksums(payload: Mapping[str, Any]) -> dict[str, int]:
    """The CRC-32 of every tensor in ``payload`` (nested dicts and lists), by its path (``model/actor.0.weight``).

    Examples:
        >>> import torch
        >>> tensor_checksums({"model": {"w": torch.zeros(2)}, "iteration": 3})
        {'model/w': 1696784233}
    """
    sums = {}
    for name, tensor in _tensors({k: v for k, v in payload.items() if k != CHECKSUMS_KEY}):
        if tensor.layout != torch.strided or tensor.is_quantized:
            continue
        data = tensor.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy()
        sums[name] = zlib.crc32(data)
    return sums


def verify_checksums(payload: Mapping[str, Any], path: Any = None) -> None:
    """Raises if a tensor of ``payload`` differs from the one :func:`save_checkpoint` wrote (a file without
    ``"checksums"``, written before they were, passes).

    Raises:
        CheckpointError: naming the first tensor whose CRC-32 differs, or that is missing.
    """
    saved = payload.get(CHECKSUMS_KEY)
    if not isinstance(saved, Mapping):
        return
    found = tensor_checksums(payload)
    for name, crc in saved.items():
        if found.get(name) != crc:
            what = "is missing" if name not in found else "fails its checksum"
            raise CheckpointError(f"checkpoint {path} is corrupt: tensor {name} {what} (the file changed after "
                                  "it was written); use another checkpoint of the run (checkpoints/iter_<n>.pt)")


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Loads a checkpoint written by :func:`save_checkpoint`.

    Load on the CPU (the default) to restore a run: ``load_state_dict`` moves
    weights and optimizer states to the parameters' device, and RNG states must
    stay CPU byte tensors.

    Raises:
        CheckpointNotFoundError: (a ``FileNotFoundError``) naming the missing path.
        CheckpointError: (a ``ValueError``) naming a file that is truncated, corrupt (a
            tensor fails its checksum) or not a checkpoint dict.

    Examples:
        >>> load_checkpoint("/nonexistent/last.pt")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.CheckpointNotFoundError: no checkpoint at /nonexistent/last.pt
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointNotFoundError(f"no checkpoint at {path}")
    try:
        # weights_only=False: checkpoints hold the config and RNG states (numpy arrays,
        # python tuples), which the weights-only unpickler rejects. Only load files you wrote.
        payload = torch.load(path, map_location=map_location, weights_only=False)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise CheckpointError(
            f"checkpoint {path} cannot be read ({path.stat().st_size} bytes; truncated or not a torch checkpoint): {reason}"
        ) from err
    if not isinstance(payload, dict):
        raise CheckpointError(f"checkpoint {path} holds a {type(payload).__name__}, not a checkpoint dict")
    verify_checksums(payload, path)
    return payload


#: The keys of :func:`rng_state` before it was TorchRL's ``GlobalRNGState``: checkpoints written then still resume.
_LEGACY_RNG_KEYS = {"torch": "torch_cpu", "cuda": "torch_cuda"}
#: Accelerator generators a checkpoint may hold, and whether this machine has the device.
_ACCELERATOR_RNG = {
    "torch_cuda": lambda: torch.cuda.is_available(),
    "torch_xpu": lambda: getattr(torch, "xpu", None) is not None and torch.xpu.is_available(),
    "torch_mps": lambda: getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available(),
}


def rng_state() -> dict[str, Any]:
    """The state of python's, numpy's and torch's global generators: TorchRL's :class:`~torchrl.checkpoint.GlobalRNGState`.

    Its keys are ``python``, ``numpy``, ``torch_cpu`` and, once the device is in use,
    ``torch_cuda`` (or ``torch_xpu``, ``torch_mps``).

    Examples:
        >>> s = rng_state(); a = torch.rand(1)
        >>> set_rng_state(s); bool(torch.rand(1) == a)
        True
        >>> sorted(s)[:3]
        ['numpy', 'python', 'torch_cpu']
    """
    return GlobalRNGState().state_dict()


def set_rng_state(state: Mapping[str, Any]) -> None:
    """Restores the generators saved by :func:`rng_state` (or by its earlier, own format: ``torch``, ``cuda``).

    Through :class:`~torchrl.checkpoint.GlobalRNGState`, except that the state of an
    accelerator this machine lacks is left out rather than refused: TorchRL raises
    ``RuntimeError`` for a CUDA state without CUDA (``tests/utils/test_checkpoint.py``
    checks it), and a run trained on a GPU resumes on a CPU as it did before.
    """
    state = {_LEGACY_RNG_KEYS.get(key, key): value for key, value in state.items()}
    state = {key: value for key, value in state.items() if key not in _ACCELERATOR_RNG or _ACCELERATOR_RNG[key]()}
    GlobalRNGState().load_state_dict(state)


def check_model_matches(checkpoint_config: Mapping[str, Any], model_config: Mapping[str, Any], *, path: Any = None) -> None:
    """Raises if a checkpoint was written for a different model than ``model_config``.

    Both configs are :attr:`parkour_torchrl.modules.teacher.TeacherModel.config`
    dicts; the actor name and its keyword arguments must agree.

    Raises:
        CheckpointError: (a ``ValueError``) naming the checkpoint's model and the current one.

    Examples:
        >>> check_model_matches({"actor_name": "moe", "actor_kwargs": {}}, {"actor_name": "mlp_large", "actor_kwargs": {}})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.CheckpointError: checkpoint holds model 'moe' {} but the current model is 'mlp_large' {}
    """
    ckpt = (checkpoint_config.get("actor_name"), dict(checkpoint_config.get("actor_kwargs", {})))
    cur = (model_config.get("actor_name"), dict(model_config.get("actor_kwargs", {})))
    if ckpt != cur:
        where = f" ({path})" if path is not None else ""
        raise CheckpointError(
            f"checkpoint{where} holds model {ckpt[0]!r} {ckpt[1]} but the current model is {cur[0]!r} {cur[1]}"
        )


def load_model_state(model: torch.nn.Module, checkpoint: Mapping[str, Any], *, path: Any = None) -> None:
    """Loads ``checkpoint["model"]`` into ``model`` after checking they describe the same networks.

    ``model`` must have a ``config`` attribute (as :class:`TeacherModel` does); the
    checkpoint's ``model_config`` must match it (:func:`check_model_matches`), and
    the state dict must load strictly.

    Raises:
        CheckpointError: (a ``ValueError``) the checkpoint is for another model, naming both.
    """
    if "model" not in checkpoint or "model_config" not in checkpoint:
        raise CheckpointError(f"checkpoint{'' if path is None else f' {path}'} has no 'model'/'model_config' entry")
    check_model_matches(checkpoint["model_config"], model.config, path=path)
    try:
        model.load_state_dict(checkpoint["model"])
    except RuntimeError as err:
        raise CheckpointError(
            f"checkpoint{'' if path is None else f' {path}'} (model {checkpoint['model_config'].get('actor_name')!r}) "
            f"does not fit the current model {model.config.get('actor_name')!r}: {err}"
        ) from err


def _unwrap_env(env: Any) -> Any:
    # A TransformedEnv keeps the curriculum on its base env. isinstance, not
    # hasattr(env, "base_env"): ParallelEnv forwards unknown attribute names to its
    # workers, so hasattr is true for it and the loop would never end.
    while isinstance(env, TransformedEnv):
        env = env.base_env
    return env


def _curriculum_state(base: Any) -> Any:
    """The curriculum of a base env: its dict, ``{"workers": [dict, ...]}`` for a batched env, or None."""
    if isinstance(base, BatchedEnvBase):
        if not _workers_have_curriculum(base):
            return None
        return {"workers": list(base.curriculum_state_dict())}  # a ParallelEnv dispatches to each worker
    if hasattr(base, "curriculum_state_dict"):
        return base.curriculum_state_dict()
    return None


def _workers_have_curriculum(base: BatchedEnvBase) -> bool:
    if isinstance(base, ParallelEnv):
        # The workers are asked only when their env is a ParkourEnv, through any TransformedEnv.
        return all(re.search(r"\bParkourEnv\(", s) for s in worker_env_strings(base))
    if base.is_closed:
        base.start()
    return all(hasattr(_unwrap_env(env), "curriculum_state_dict") for env in base._envs)


def _load_curriculum_state(base: Any, state: Any, path: Any = None) -> None:
    where = "" if path is None else f" {path}"
    workers = state.get("workers") if isinstance(state, Mapping) else None
    if isinstance(base, BatchedEnvBase):
        if workers is None or len(workers) != base.num_workers:
            have = "a single env's curriculum" if workers is None else f"the curricula of {len(workers)} workers"
            raise CheckpointError(f"checkpoint{where} holds {have} but the env has {base.num_workers} workers")
        if not _workers_have_curriculum(base):
            raise CheckpointError(f"checkpoint{where} holds curricula but the env's workers have none")
        for index, worker_state in enumerate(workers):
            if isinstance(base, ParallelEnv):
                base[index].load_curriculum_state_dict(worker_state)  # a view on worker `index` alone
            else:
                _unwrap_env(base._envs[index]).load_curriculum_state_dict(worker_state)
        return
    if workers is not None:
        raise CheckpointError(
            f"checkpoint{where} holds the curricula of {len(workers)} workers but the env is a single {type(base).__name__}"
        )
    if hasattr(base, "load_curriculum_state_dict"):
        base.load_curriculum_state_dict(state)


def _stochastic_transforms(env: Any) -> list:
    """The noise transforms of a torchrl env (none for other objects)."""
    if not isinstance(env, (EnvBase, torch.nn.Module)):
        return []
    from parkour_torchrl.transforms import stochastic_transforms

    return stochastic_transforms(env)


def _noise_generator_states(env: Any, device: torch.device) -> list[torch.Tensor]:
    return [t.generator(device).get_state() for t in _stochastic_transforms(env)]


def make_training_checkpoint(
    *,
    iteration: int,
    model: torch.nn.Module,
    optimizers: Mapping[str, torch.optim.Optimizer],
    config: Mapping[str, Any] | None = None,
    env: Any = None,
    extra: Mapping[str, Any] | None = None,
    ranks: Sequence[Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Everything needed to continue a run after ``iteration`` (0-based, completed).

    Holds the model's state dict and rebuild config (``model.config``), every
    optimizer (their param groups carry the adapted learning rate), the env's
    curriculum (``curriculum_state_dict()``, if it has one) and the random state:
    the global generators and those of the env's noise transforms.

    Args:
        iteration: the last completed iteration.
        model: a module with a ``config`` attribute (e.g. ``TeacherModel``).
        optimizers: name -> optimizer.
        config: the run's full configuration (plain dict).
        env: the (transformed) env, for the curriculum and noise generator states.
        extra: anything else to store.
        ranks: in a ``torchrun`` job, every rank's :func:`rank_state` in rank order
            (stored as ``"ranks"``); ``None`` for a single process.

    Examples:
        >>> import torch
        >>> net = torch.nn.Linear(2, 2); net.config = {"actor_name": "linear", "actor_kwargs": {}}
        >>> opt = torch.optim.Adam(net.parameters())
        >>> ckpt = make_training_checkpoint(iteration=4, model=net, optimizers={"main": opt})
        >>> restore_training_checkpoint(ckpt, model=net, optimizers={"main": opt})
        5
        >>> restore_random_state(ckpt)
    """
    base = _unwrap_env(env) if env is not None else None
    payload: dict[str, Any] = {
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "iteration": int(iteration),
        "model": model.state_dict(),
        "model_config": dict(getattr(model, "config", {})),
        "optimizers": {name: opt.state_dict() for name, opt in optimizers.items()},
        "config": dict(config) if config is not None else None,
        "rng": rng_state(),
        "curriculum": _curriculum_state(base) if base is not None else None,
        "noise_generators": _noise_generator_states(env, getattr(base, "device", torch.device("cpu")))
        if env is not None
        else [],
    }
    if extra:
        payload["extra"] = dict(extra)
    if ranks is not None:
        payload["ranks"] = [dict(state) for state in ranks]
    return payload


#: The entries of a checkpoint that differ between the ranks of a ``torchrun`` job.
RANK_STATE_KEYS: tuple[str, ...] = ("rng", "curriculum", "noise_generators")


def rank_state(env: Any = None) -> dict[str, Any]:
    """This process's own share of a checkpoint: its random generators and its env's curriculum and noise.

    The model and optimizers are the same on every rank and stored once; this is what
    rank 0 gathers from each rank for :func:`make_training_checkpoint`'s ``ranks``.

    Examples:
        >>> sorted(rank_state())
        ['curriculum', 'noise_generators', 'rng']
    """
    base = _unwrap_env(env) if env is not None else None
    return {
        "rng": rng_state(),
        "curriculum": _curriculum_state(base) if base is not None else None,
        "noise_generators": _noise_generator_states(env, getattr(base, "device", torch.device("cpu")))
        if env is not None else [],
    }


def checkpoint_for_rank(checkpoint: Mapping[str, Any], rank: int, world_size: int, *, path: Any = None
                        ) -> dict[str, Any]:
    """``checkpoint`` with rank ``rank``'s own random and env state in place of rank 0's, for its resume.

    A checkpoint resumes on as many ranks as wrote it: each rank's envs, curriculum
    and generators are its own, and another count has no rank to take them from.

    Raises:
        CheckpointError: when the checkpoint was written by a different number of ranks, naming both.

    Examples:
        >>> checkpoint_for_rank({"iteration": 3, "rng": "one"}, 0, 1)["rng"]
        'one'
        >>> checkpoint_for_rank({"iteration": 3}, 1, 2)
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.CheckpointError: checkpoint was written by 1 process but this job has 2 ranks; resume it with as many (torchrun --nnodes x --nproc_per_node = 1)
    """
    ranks = checkpoint.get("ranks")
    saved = 1 if ranks is None else len(ranks)
    if saved != world_size:
        where = "" if path is None else f" {path}"
        raise CheckpointError(
            f"checkpoint{where} was written by {saved} {'process' if saved == 1 else 'ranks'} but this job has "
            f"{world_size} {'process' if world_size == 1 else 'ranks'}; resume it with as many "
            f"(torchrun --nnodes x --nproc_per_node = {saved})"
        )
    if ranks is None:
        return dict(checkpoint)
    return {**checkpoint, **{key: ranks[rank][key] for key in RANK_STATE_KEYS}}


def weights_only(checkpoint: Mapping[str, Any]) -> dict[str, Any]:
    """The part of a training checkpoint that evaluation, distillation and export read.

    Keeps the model's state dict (as float32 on the CPU), its rebuild config, the run's
    config and the iteration, and a student's stored teacher (``extra``: what
    ``recipes/evaluate.py`` compares it with); drops the optimizers, random state and curriculum (about
    two thirds of a teacher checkpoint), so a trained teacher can travel in a repository.
    Such a file loads with :func:`load_checkpoint` and serves ``recipes/evaluate.py``;
    it cannot resume training.

    Examples:
        >>> import torch
        >>> net = torch.nn.Linear(2, 2); net.config = {"actor_name": "linear", "actor_kwargs": {}}
        >>> full = make_training_checkpoint(iteration=4, model=net, optimizers={"main": torch.optim.Adam(net.parameters())})
        >>> sorted(weights_only(full))
        ['config', 'format_version', 'iteration', 'model', 'model_config', 'weights_only']
    """
    missing = [key for key in ("model", "model_config") if key not in checkpoint]
    if missing:
        raise CheckpointError(f"not a model checkpoint: it lacks {missing}")

    def cpu32(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {name: value.detach().to("cpu", torch.float32) if value.is_floating_point() else value.detach().cpu()
                for name, value in state.items()}

    copy = {"format_version": checkpoint.get("format_version", CHECKPOINT_FORMAT_VERSION),
            "iteration": checkpoint.get("iteration"), "model": cpu32(checkpoint["model"]),
            "model_config": dict(checkpoint["model_config"]), "config": checkpoint.get("config"), "weights_only": True}
    extra = checkpoint.get("extra") or {}
    if "teacher_model" in extra:  # a student's teacher: what evaluation compares it with, and export's policy=teacher
        copy["extra"] = {"teacher_config": dict(extra["teacher_config"]), "teacher_model": cpu32(extra["teacher_model"])}
    return copy


def restore_training_checkpoint(
    checkpoint: Mapping[str, Any],
    *,
    model: torch.nn.Module,
    optimizers: Mapping[str, torch.optim.Optimizer],
    env: Any = None,
    path: Any = None,
) -> int:
    """Loads the model, optimizers and curriculum of a checkpoint; returns the iteration to run next.

    The random state is restored separately by :func:`restore_random_state`, to be
    called once the collector has reset the env: the reset draws random numbers
    that the uninterrupted run drew before the checkpoint was written.

    The model must match the checkpoint's (:func:`load_model_state` raises a
    ``ValueError`` naming both otherwise); the optimizers must be the same set.

    Raises:
        CheckpointError: (a ``ValueError``) on a model or optimizer mismatch.
    """
    load_model_state(model, checkpoint, path=path)
    saved = checkpoint.get("optimizers", {})
    if set(saved) != set(optimizers):
        raise CheckpointError(f"checkpoint has optimizers {sorted(saved)} but the run has {sorted(optimizers)}")
    for name, opt in optimizers.items():
        opt.load_state_dict(saved[name])
    if env is not None:
        if checkpoint.get("curriculum") is not None:
            _load_curriculum_state(_unwrap_env(env), checkpoint["curriculum"], path)
    return int(checkpoint["iteration"]) + 1


def restore_random_state(checkpoint: Mapping[str, Any], env: Any = None) -> None:
    """Restores the global generators and those of the env's noise transforms from a checkpoint."""
    if env is not None:
        states = checkpoint.get("noise_generators") or []
        base = _unwrap_env(env)
        device = getattr(base, "device", torch.device("cpu"))
        if states:
            transforms = _stochastic_transforms(env)
            if len(states) != len(transforms):
                raise CheckpointError(
                    f"checkpoint has {len(states)} noise generator states but the env has {len(transforms)} noise transforms"
                )
            # Before the global RNG: creating a generator may draw its seed from it.
            for t, s in zip(transforms, states):
                t.generator(device).set_state(s.cpu())
    if "rng" in checkpoint:
        set_rng_state(checkpoint["rng"])
