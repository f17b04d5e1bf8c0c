import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.objectives.value import GAE

from tests.objectives.parkour_env_double import ParkourEnvDouble
from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms

NUM_ENVS, STEPS = 16, 8


def collect_batch(actor_name: str, seed: int = 0, noise: bool = True, **actor_kwargs):
    """A model and one GAE-annotated batch collected from the env double."""
    torch.manual_seed(seed)
    model = TeacherModel(actor_name, **actor_kwargs)
    env = TransformedEnv(ParkourEnvDouble(NUM_ENVS, episode_length=STEPS), teacher_env_transforms(noise=noise))
    collector = Collector(
        env, model.policy, frames_per_batch=NUM_ENVS * STEPS, total_frames=-1,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown()
    with torch.no_grad():
        GAE(gamma=0.99, lmbda=0.95, value_network=model.critic, average_gae=False)(batch)
    return model, batch


@pytest.fixture(scope="module")
def moe_batch():
    return collect_batch("moe")


@pytest.fixture(scope="module")
def mlp_batch():
    return collect_batch("mlp_small")


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    # Tiny matmuls on a shared 2-core machine run many times faster on one thread.
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
