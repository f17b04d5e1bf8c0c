"""Networks: the sparse MoE layer, the actor zoo of paper Table I and the encoders."""

from parkour_torchrl.modules.actors import (
    ACTOR_NAMES,
    MLP_HIDDEN,
    MOE_AUX_LOSS_KEY,
    MOE_GATES_KEY,
    MOE_NOISE_KEY,
    MoEActor,
    MoEActorNet,
    count_parameters,
    make_actor,
    make_actor_net,
    replay_routing_noise,
)
from parkour_torchrl.modules.encoders import (
    DEPTH_YAW_SCALE,
    DepthBackbone,
    DepthEncoder,
    HistoryEncoder,
    PhysicsEncoder,
    ScandotsEncoder,
    VelocityEstimator,
    make_critic_net,
)
from parkour_torchrl.modules.moe import SparseMoE, cv_squared, dense_moe_reference

__all__ = [
    "ACTOR_NAMES",
    "DEPTH_YAW_SCALE",
    "DepthBackbone",
    "DepthEncoder",
    "HistoryEncoder",
    "PhysicsEncoder",
    "ScandotsEncoder",
    "VelocityEstimator",
    "make_critic_net",
    "MLP_HIDDEN",
    "MOE_AUX_LOSS_KEY",
    "MOE_GATES_KEY",
    "MOE_NOISE_KEY",
    "MoEActor",
    "MoEActorNet",
    "SparseMoE",
    "count_parameters",
    "cv_squared",
    "dense_moe_reference",
    "make_actor",
    "make_actor_net",
    "replay_routing_noise",
]
