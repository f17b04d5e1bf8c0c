"""What this process can know of a ``ParallelEnv``'s workers without asking them."""

from __future__ import annotations

from torchrl.envs import ParallelEnv


def worker_env_strings(env: ParallelEnv) -> list[str]:
    """The ``str()`` of each worker's env, from TorchRL's metadata (built in this process).

    Asking a worker for an attribute its env lacks kills that worker, so the checkpoint
    and noise helpers read the workers' env classes and transforms from these strings
    instead (``TransformedEnv(env=ParkourEnv(), transform=Compose(...))``).
    """
    meta = env.meta_data
    return [m.env_str or "" for m in (meta if isinstance(meta, list) else [meta])]
