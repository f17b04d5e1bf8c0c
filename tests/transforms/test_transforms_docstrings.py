"""The ``Examples:`` blocks of the public transforms run and print what they show."""

from __future__ import annotations

import doctest

import pytest

import parkour_torchrl.transforms.depth as depth
import parkour_torchrl.transforms.proprio as proprio
import parkour_torchrl.transforms.stochastic as stochastic


@pytest.mark.parametrize("module", [depth, proprio, stochastic], ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
