"""What the depth steps share: input checks, per-key application and spec mapping."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded

from parkour_torchrl import layout
from parkour_torchrl.transforms.stochastic import present_entries

_DEFAULT_KEYS = [layout.DEPTH_KEY]


def _check_image(name: str, value: torch.Tensor) -> None:
    if value.ndim < 2:
        raise ValueError(f"{name} expects images of shape (..., H, W), got shape {tuple(value.shape)}")
    if not value.dtype.is_floating_point:
        raise ValueError(f"{name} expects floating-point depth, got dtype {value.dtype}")


class _KeywiseCallMixin:
    """``_call``/``forward`` that apply ``_apply_transform`` to every in_key.

    Unlike ``Transform._call`` it never lets two keys share memory: when a step
    returns its input (noise disabled) or a view of it (the crop) and writes it
    to a different ``out_key``, the result is copied, so that editing one entry
    in place never changes the other.
    """

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for _, in_key, out_key, value in present_entries(self, next_tensordict):
            result = self._apply_transform(value)
            if out_key != in_key and result.untyped_storage().data_ptr() == value.untyped_storage().data_ptr():
                result = result.clone(memory_format=torch.contiguous_format)
            next_tensordict.set(out_key, result)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        keys = set(observation_spec.keys(True, True))
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if in_key not in keys:
                raise KeyError(f"{type(self).__name__}: in_key {in_key!r} is not in the observation spec")
            spec = observation_spec[in_key].clone()
            if len(spec.shape) < 2:
                raise ValueError(
                    f"{type(self).__name__}: {in_key!r} must hold images (..., H, W), spec shape is {tuple(spec.shape)}"
                )
            observation_spec[out_key] = self._transform_image_spec(spec)
        return observation_spec

    def _transform_image_spec(self, spec: TensorSpec) -> TensorSpec:
        return spec


def _spec_through(transform, spec: TensorSpec) -> TensorSpec:
    """Spec of a deterministic, shape-changing, order-preserving step.

    Like TorchRL's ``Resize``/``Crop``: a ``Bounded`` box is mapped by applying
    the step to its bounds (valid because crop is a selection and area resize a
    convex combination); other specs only get the new shape.
    """
    if isinstance(spec, Bounded):
        low = transform._apply_transform(spec.space.low)
        high = transform._apply_transform(spec.space.high)
        return Bounded(low=low, high=high, shape=low.shape, dtype=spec.dtype, device=spec.device)
    shape = transform._apply_transform(torch.zeros(spec.shape, dtype=spec.dtype)).shape
    return Unbounded(shape=shape, dtype=spec.dtype, device=spec.device)


def _spec_with_fill(spec: TensorSpec, fill_value: float) -> TensorSpec:
    # A fill value outside a Bounded box would break the box: widen it to Unbounded.
    if isinstance(spec, Bounded) and not (
        bool((spec.space.low <= fill_value).all()) and bool((spec.space.high >= fill_value).all())
    ):
        return Unbounded(shape=spec.shape, dtype=spec.dtype, device=spec.device)
    return spec


def _keys_or_default(in_keys, out_keys):
    if in_keys is None:
        in_keys = list(_DEFAULT_KEYS)
    if out_keys is None:
        out_keys = in_keys
    return in_keys, out_keys
