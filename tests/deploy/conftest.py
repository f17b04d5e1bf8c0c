"""Small trained-looking models for the deploy tests: seeded, with a router that spreads its tokens."""

import pytest
import torch

from parkour_torchrl.modules.student import StudentModel
from parkour_torchrl.modules.teacher import TeacherModel


def _moe_teacher(seed: int) -> TeacherModel:
    torch.manual_seed(seed)
    teacher = TeacherModel("moe")
    # a zero-initialised router sends every token to the same experts; a trained one does not
    torch.nn.init.normal_(teacher.actor.net.moe.w_gate, std=0.1)
    return teacher.eval()


@pytest.fixture(scope="module")
def moe_teacher() -> TeacherModel:
    return _moe_teacher(0)


@pytest.fixture(scope="module")
def moe_student(moe_teacher) -> StudentModel:
    torch.manual_seed(1)
    return StudentModel.from_teacher(moe_teacher).deploy()
