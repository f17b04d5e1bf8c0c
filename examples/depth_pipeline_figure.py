"""A PNG strip of one synthetic depth image after each step of the depth pipeline (cf. paper Fig. 3).

The image is ray-cast analytically: a pinhole camera (160 x 120, 87 deg
horizontal FOV, pitched 23 deg down, 0.45 m above the floor, as on the Go2)
looking at a floor and a 32 cm box 1.0 m ahead. Each panel is the output of one
step of ``make_depth_pipeline("train")``, run step by step on the same
TensorDict. For the picture the contour step is forced on (``contour_prob=1``;
the paper applies it to 10 % of the images); every other figure is the paper's.

Usage::

    python examples/depth_pipeline_figure.py [--out outputs/depth_pipeline.png] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from parkour_torchrl import layout  # noqa: E402
from parkour_torchrl.transforms import make_depth_pipeline  # noqa: E402

SKY_DEPTH = 10.0  # rays that hit nothing: beyond the far clip
METRIC_VMAX = 3.2  # colour scale of the metric panels, a little past the far clip


def synthetic_depth(
    height: int = layout.DEPTH_HEIGHT,
    width: int = layout.DEPTH_WIDTH,
    *,
    camera_height: float = 0.45,
    pitch_deg: float = 23.0,
    hfov_deg: float = 87.0,
    box_near: float = 1.0,
    box_depth: float = 0.6,
    box_half_width: float = 0.5,
    box_height: float = 0.32,
) -> np.ndarray:
    """Depth along the optical axis (metres) of a floor with one box, shape (H, W)."""
    focal = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    # Camera frame: x right, y down, z forward; ray scaled so that its z is 1 (t = depth).
    ray_cam = np.stack([(u - width / 2) / focal, (v - height / 2) / focal, np.ones_like(u)], -1)
    pitch = math.radians(pitch_deg)
    # World frame: x right, y down, z forward (horizontal); pitching the camera down
    # rotates its axes about x.
    rot = np.array([[1, 0, 0], [0, math.cos(pitch), math.sin(pitch)], [0, -math.sin(pitch), math.cos(pitch)]])
    ray = ray_cam @ rot.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(ray[..., 1] > 0, camera_height / ray[..., 1], np.inf)
        # Slab intersection with the box [x0, x1] x [y0, y1] x [z0, z1] (camera at the origin).
        lo = np.array([-box_half_width, camera_height - box_height, box_near])
        hi = np.array([box_half_width, camera_height, box_near + box_depth])
        t1, t2 = lo / ray, hi / ray
        t_enter = np.nanmax(np.minimum(t1, t2), -1)
        t_exit = np.nanmin(np.maximum(t1, t2), -1)
    t_box = np.where((t_enter <= t_exit) & (t_exit > 0), np.maximum(t_enter, 0), np.inf)
    depth = np.minimum(t_floor, t_box)
    return np.where(np.isfinite(depth), depth, SKY_DEPTH).astype(np.float32)


def strip_figure(panels: list[tuple[str, torch.Tensor]]):
    """The strip: the metric panels on one colour scale (0 to 3.2 m), the normalised one on its own, a bar for each."""
    fig, axes = plt.subplots(1, len(panels), figsize=(2.6 * len(panels), 3.1), constrained_layout=True)
    metric_image = normalised_image = None
    for ax, (title, image) in zip(axes, panels):
        normalised = title.startswith("7.")
        shown = ax.imshow(image.numpy(), cmap="viridis", vmin=-0.5 if normalised else 0.0,
                          vmax=0.5 if normalised else METRIC_VMAX, interpolation="nearest")
        if normalised:
            normalised_image = shown
        else:
            metric_image = shown
        ax.set_title(f"{title}\n{tuple(image.shape)}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    metric_axes = [ax for ax, (title, _) in zip(axes, panels) if not title.startswith("7.")]
    if metric_image is not None:
        bar = fig.colorbar(metric_image, ax=metric_axes, location="bottom", fraction=0.08, aspect=60)
        bar.set_label("depth (m), one scale for panels 0-6", fontsize=8)
    if normalised_image is not None:
        bar = fig.colorbar(normalised_image, ax=[axes[-1]], location="bottom", fraction=0.08, aspect=12)
        bar.set_label("normalised depth", fontsize=8)
    return fig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/depth_pipeline.png"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    depth = synthetic_depth()
    depth = depth + rng.normal(0.0, 0.005, depth.shape).astype(np.float32)  # a little sensor noise
    data = TensorDict(depth=torch.from_numpy(depth)[None, None], batch_size=[1])

    pipeline = make_depth_pipeline("train", seed=args.seed, contour_prob=1.0)
    titles = {
        "ClipTransform": "1. clip [0.15, 3] m",
        "DepthContourArtifacts": "2. contour (forced on)",
        "DepthCrop": "3. crop L20 R5 B16",
        "DepthRectangleArtifacts": "4. rectangle artifacts",
        "DepthGaussianBlur": "5. blur (k3, random sigma)",
        "DepthResize": "6. resize 58 x 87",
        "DepthNormalize": "7. normalise [-0.5, 0.5]",
    }
    panels = [("rendered depth (m)", data["depth"][0, 0].clone())]
    for step in pipeline:
        data = step(data)
        panels.append((titles[type(step).__name__], data["depth"][0, 0].clone()))

    fig = strip_figure(panels)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=130)
    print(f"wrote {args.out} ({len(panels)} panels; final image {tuple(panels[-1][1].shape)}, "
          f"range [{panels[-1][1].min():.3f}, {panels[-1][1].max():.3f}])")


if __name__ == "__main__":
    main()
