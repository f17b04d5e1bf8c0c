"""Behaviour-preserving changes keep the recorded seeded rollout and teacher smoke run (tests/reference_runs.py)."""

import pytest
import torch

from tests import reference_runs


@pytest.fixture(scope="module")
def recorded():
    return torch.load(reference_runs.REFERENCE)


def _assert_same(actual, expected):
    assert sorted(actual) == sorted(expected), "the set of recorded keys changed"
    for name in expected:
        # float64 sums of float32 values: equal on the same CPU kernels; the tolerance only
        # absorbs summation order, far below any behaviour change
        torch.testing.assert_close(actual[name], expected[name], rtol=1e-6, atol=1e-6, msg=lambda m: f"{name}: {m}")


def test_seeded_env_rollout_matches_the_recording(recorded):
    _assert_same(reference_runs.env_rollout(), recorded["env_rollout"])


def test_teacher_smoke_run_matches_the_recording(recorded, tmp_path):
    _assert_same(reference_runs.teacher_smoke_run(), recorded["teacher_smoke_run"])
