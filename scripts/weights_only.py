"""Write the weights-only copy of a training checkpoint (:func:`parkour_torchrl.utils.weights_only`).

    python scripts/weights_only.py outputs/ppo_teacher/moe/<time>/checkpoints/last.pt teacher_moe.pt

The copy (model state dict in float32, model and run config, iteration) is what
``recipes/evaluate.py checkpoint=...`` and a student's distillation read; it has no
optimizer or random state, so it cannot resume training. Bad input (a missing or unreadable
source, a target that cannot be written) is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from parkour_torchrl.errors import CheckpointWriteError, ConfigError
from parkour_torchrl.utils import exit_on_config_error, load_checkpoint, save_checkpoint, weights_only


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", help="a checkpoint written by recipes/ppo_teacher.py")
    parser.add_argument("target", help="where to write the weights-only copy")
    args = parser.parse_args(argv)
    source = Path(args.source)
    # a missing, unreadable or non-model source, or a target that cannot be written: one line, exit status 2
    with exit_on_config_error("weights_only"):
        try:
            target = save_checkpoint(weights_only(load_checkpoint(source)), args.target)
        except CheckpointWriteError as error:
            raise ConfigError(str(error)) from None
    print(f"{target}: {target.stat().st_size / 2**20:.1f} MiB (from {source.stat().st_size / 2**20:.1f} MiB)")
    return target


if __name__ == "__main__":
    main()
