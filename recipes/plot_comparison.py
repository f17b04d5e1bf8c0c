"""Overlay the learning curves of several teacher runs, with baselines as dashed lines.

    python recipes/plot_comparison.py --run moe=outputs/ppo_teacher/moe/<time> \
        --run mlp_large=outputs/ppo_teacher/mlp_large/<time> \
        --baseline random=outputs/random_baseline/<time>/random_baseline.json --out curves.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from parkour_torchrl.eval import plot_run_comparison


def _label_and_path(text: str) -> tuple[str, Path]:
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(f"expected LABEL=PATH, got {text!r}")
    return label, Path(path)


def _scalars_dir(run_dir: Path) -> Path:
    """A run directory's CSVLogger ``scalars`` folder (``csv/<exp_name>/scalars``), or the folder itself."""
    found = sorted(run_dir.glob("csv/*/scalars"))
    if found:
        return found[0]
    if run_dir.is_dir():
        return run_dir
    raise FileNotFoundError(f"no run directory or scalars folder at {run_dir}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=_label_and_path, action="append", required=True, help="LABEL=RUN_DIR")
    parser.add_argument("--baseline", type=_label_and_path, action="append", default=[], help="LABEL=JSON")
    parser.add_argument("--smooth", type=int, default=5, help="moving-average width in iterations")
    parser.add_argument("--out", type=Path, default=Path("outputs/comparison.png"))
    parser.add_argument("--title", default=None)
    args = parser.parse_args()
    runs = {label: _scalars_dir(path) for label, path in args.run}
    baselines = {label: json.loads(path.read_text()) for label, path in args.baseline}
    out = plot_run_comparison(runs, args.out, baselines=baselines, smooth=args.smooth, title=args.title)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
