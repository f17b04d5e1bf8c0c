"""Networks: the sparse MoE layer, the actor zoo of paper Table I, the encoders and the models.

What an extension needs:

- :class:`TeacherModel` (and :class:`StudentModel`, distilled from it) takes a zoo name
  or any network from the 591-wide actor input to the 12 action means
  (``TeacherModel(my_net)``; ``examples/custom_actor.py``);
- :mod:`parkour_torchrl.modules.auxiliary` is how an actor declares auxiliary losses
  (``aux_loss_keys`` on a TensorDict module, ``aux_loss_names`` on a network wrapped by
  :class:`NetworkActor`) and recorded noise (``replay_keys``); the PPO and DAgger losses
  read it. The MoE actor is its first user.

``dense_moe_reference`` (the slow all-experts MoE that checks :class:`SparseMoE`) stays
in :mod:`parkour_torchrl.modules.moe`.
"""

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
from parkour_torchrl.modules.auxiliary import (
    AuxiliaryLosses,
    NetworkActor,
    aux_loss_keys,
    aux_loss_terms,
    replay_keys,
    replay_recorded_noise,
    total_aux_loss,
)
from parkour_torchrl.modules.encoders import (
    DepthEncoder,
    HistoryEncoder,
    PhysicsEncoder,
    ScandotsEncoder,
    VelocityEstimator,
    make_critic_net,
)
from parkour_torchrl.modules.moe import SparseMoE
from parkour_torchrl.modules.moe_module import SparseMoEModule
from parkour_torchrl.modules.teacher import TeacherModel
from parkour_torchrl.modules.student import StudentModel

__all__ = [
    "ACTOR_NAMES",
    "AuxiliaryLosses",
    "DepthEncoder",
    "HistoryEncoder",
    "MLP_HIDDEN",
    "MOE_AUX_LOSS_KEY",
    "MOE_GATES_KEY",
    "MOE_NOISE_KEY",
    "MoEActor",
    "MoEActorNet",
    "NetworkActor",
    "PhysicsEncoder",
    "ScandotsEncoder",
    "SparseMoE",
    "SparseMoEModule",
    "StudentModel",
    "TeacherModel",
    "VelocityEstimator",
    "aux_loss_keys",
    "aux_loss_terms",
    "count_parameters",
    "make_actor",
    "make_actor_net",
    "make_critic_net",
    "replay_keys",
    "replay_recorded_noise",
    "replay_routing_noise",
    "total_aux_loss",
]
