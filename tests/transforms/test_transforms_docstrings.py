"""The ``Examples:`` blocks of the public transforms run and print what they show."""

from __future__ import annotations

import doctest

import pytest

import parkour_torchrl.transforms.depth.artifacts as depth_artifacts
import parkour_torchrl.transforms.depth.config as depth_config
import parkour_torchrl.transforms.depth.deploy as depth_deploy
import parkour_torchrl.transforms.depth.pipeline as depth_pipeline
import parkour_torchrl.transforms.depth.resampling as depth_resampling
import parkour_torchrl.transforms.depth.steps as depth_steps
import parkour_torchrl.transforms.proprio as proprio
import parkour_torchrl.transforms.stochastic as stochastic

MODULES = [depth_artifacts, depth_config, depth_deploy, depth_pipeline, depth_resampling, depth_steps,
           proprio, stochastic]


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
