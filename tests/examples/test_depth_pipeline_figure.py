"""examples/depth_pipeline_figure.py: the docs' depth strip has colour bars for its two scales."""

import importlib.util
from pathlib import Path

import torch

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "depth_pipeline_figure.py"


def test_the_strip_has_a_colour_bar_for_the_metres_and_one_for_the_normalised_image():
    spec = importlib.util.spec_from_file_location("depth_pipeline_figure_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    panels = [("rendered depth (m)", torch.rand(12, 16) * 3), ("1. clip [0.15, 3] m", torch.rand(12, 16) * 3),
              ("7. normalise [-0.5, 0.5]", torch.rand(6, 8) - 0.5)]
    fig = module.strip_figure(panels)
    try:
        bars = [ax for ax in fig.axes if ax.get_xlabel()]  # the colour bars are the labelled axes
        labels = sorted(ax.get_xlabel() for ax in bars)
        assert labels == ["depth (m), one scale for panels 0-6", "normalised depth"]
        scales = sorted((round(ax.get_xlim()[0], 2), round(ax.get_xlim()[1], 2)) for ax in bars)
        assert scales == [(-0.5, 0.5), (0.0, module.METRIC_VMAX)]
    finally:
        module.plt.close(fig)
