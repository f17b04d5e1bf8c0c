"""Sim-to-real observation transforms, native TorchRL ``Transform``s.

- :class:`ObservationNoise` and :class:`FootContactFlip`: paper Table II noise on
  the proprioceptive observation (:meth:`ObservationNoise.paper` is the preset).
- The depth pipeline (paper Fig. 3), one transform per step
  (:class:`~torchrl.envs.ClipTransform`, :class:`DepthContourArtifacts`,
  :class:`DepthCrop`, :class:`DepthRectangleArtifacts`, :class:`DepthGaussianBlur`,
  :class:`DepthResize`, :class:`DepthNormalize`), and :func:`make_depth_pipeline`
  that composes them into a :class:`DepthPipeline` (a ``Compose`` that fuses
  clip+contour+crop and blur+resize when run whole); :func:`process_depth_frame`
  is the deploy pipeline on a numpy frame with OpenCV. They live in the package
  :mod:`parkour_torchrl.transforms.depth`, one module per concern.
- :func:`disable_noise` switches every stochastic transform in a stack off for
  evaluation; :func:`set_noise_seed` seeds them all.

Stochastic transforms are on by default, also inside ``TransformedEnv`` (which
calls ``eval()`` on them): noise is governed by ``noise_enabled``, not by
``nn.Module.training``.
"""

from parkour_torchrl.transforms.depth import (
    DepthContourArtifacts,
    DepthCrop,
    DepthGaussianBlur,
    DepthNormalize,
    DepthPipeline,
    DepthPipelineConfig,
    DepthRectangleArtifacts,
    DepthResize,
    gaussian_kernel_weights,
    make_depth_pipeline,
    process_depth_frame,
)
from parkour_torchrl.transforms.proprio import FootContactFlip, ObservationNoise
from parkour_torchrl.transforms.stochastic import (
    StochasticTransform,
    disable_noise,
    set_noise_seed,
    stochastic_transforms,
)

__all__ = [
    "DepthContourArtifacts",
    "DepthCrop",
    "DepthGaussianBlur",
    "DepthNormalize",
    "DepthPipeline",
    "DepthPipelineConfig",
    "DepthRectangleArtifacts",
    "DepthResize",
    "FootContactFlip",
    "ObservationNoise",
    "StochasticTransform",
    "disable_noise",
    "gaussian_kernel_weights",
    "make_depth_pipeline",
    "process_depth_frame",
    "set_noise_seed",
    "stochastic_transforms",
]
