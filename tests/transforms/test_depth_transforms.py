"""The depth pipeline: each step, OpenCV agreement, the composed pipeline in an env."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import ClipTransform, TransformedEnv
from torchrl.envs.utils import check_env_specs

from parkour_torchrl import layout
from parkour_torchrl.transforms import (
    DepthContourArtifacts,
    DepthCrop,
    DepthGaussianBlur,
    DepthNormalize,
    DepthPipelineConfig,
    DepthRectangleArtifacts,
    DepthResize,
    disable_noise,
    make_depth_pipeline,
    process_depth_frame,
)
from parkour_torchrl.transforms.depth import DepthPipeline
from parkour_torchrl.transforms.depth.artifacts import _bernoulli_positions
from parkour_torchrl.transforms.depth.resampling import area_resize_matrix

RAW_SHAPE = (1, layout.DEPTH_HEIGHT, layout.DEPTH_WIDTH)


def _depth(batch=(4,), seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return 4.0 * torch.rand(*batch, *RAW_SHAPE, generator=g)


def _td(depth: torch.Tensor) -> TensorDict:
    return TensorDict(depth=depth, batch_size=depth.shape[:-3])


# --- OpenCV agreement -------------------------------------------------------------


@pytest.mark.parametrize("in_hw, out_hw", [((104, 135), (58, 87)), ((120, 160), (58, 87)), ((120, 160), (60, 40))])
def test_resize_matches_opencv_inter_area(in_hw, out_hw):
    rng = np.random.default_rng(0)
    images = rng.uniform(0.15, 3.0, (3, *in_hw)).astype(np.float32)
    out = DepthResize(*out_hw)(TensorDict(depth=torch.from_numpy(images)))["depth"].numpy()
    for image, result in zip(images, out):
        expected = cv2.resize(image, out_hw[::-1], interpolation=cv2.INTER_AREA)
        np.testing.assert_allclose(result, expected, rtol=0, atol=2e-6)


@pytest.mark.parametrize("kernel_size", [3, 5])
def test_random_blur_matches_opencv_per_image(kernel_size):
    images = _depth((6,))[:, 0].contiguous()
    blur = DepthGaussianBlur(kernel_size, sigma=(0.1, 2.0), seed=0)
    out = blur(TensorDict(depth=images))["depth"]
    # Recover the per-image sigmas from the same seeded stream.
    blur.set_seed(0)
    sigmas = 0.1 + 1.9 * torch.rand(6, generator=blur.generator("cpu"), dtype=torch.float64)
    for image, result, sigma in zip(images.numpy(), out.numpy(), sigmas.tolist()):
        expected = cv2.GaussianBlur(image, (kernel_size, kernel_size), sigma)
        np.testing.assert_allclose(result, expected, rtol=0, atol=2e-6)


def test_deploy_pipeline_matches_numpy_opencv_path():
    depth = _depth((3,))
    torch_out = make_depth_pipeline("deploy")(_td(depth))["depth"]
    for frame, result in zip(depth[:, 0].numpy(), torch_out[:, 0].numpy()):
        np.testing.assert_allclose(result, process_depth_frame(frame), rtol=0, atol=3e-6)


def test_area_matrix_rows_sum_to_one():
    matrix = area_resize_matrix(135, 87)
    torch.testing.assert_close(matrix.sum(1), torch.ones(87, dtype=torch.float64))
    with pytest.raises(ValueError, match="only downsamples"):
        area_resize_matrix(10, 20)


# --- the composed pipeline ---------------------------------------------------------


@pytest.mark.parametrize("mode", ["train", "deploy"])
def test_pipeline_output_shape_and_range(mode):
    out = make_depth_pipeline(mode, seed=0)(_td(_depth((16,))))["depth"]
    assert out.shape == (16, 1, 58, 87)
    assert out.dtype == torch.float32
    assert out.min() >= -0.5 and out.max() <= 0.5
    # Regions beyond both clip bounds reach both ends of the range.
    halves = torch.full((2, *RAW_SHAPE), 5.0)
    halves[..., :60, :] = 0.05
    pipeline = make_depth_pipeline(mode, seed=0)
    with disable_noise(pipeline):  # artifacts would put far values into the near half
        out = pipeline(_td(halves))["depth"]
    torch.testing.assert_close(out[..., :20, :], torch.full_like(out[..., :20, :], -0.5), atol=1e-6, rtol=0)
    torch.testing.assert_close(out[..., 40:, :], torch.full_like(out[..., 40:, :], 0.5), atol=1e-6, rtol=0)


def test_deploy_mode_is_deterministic_and_skips_artifacts():
    pipeline = make_depth_pipeline("deploy")
    names = [type(t).__name__ for t in pipeline]
    assert names == ["DepthClip", "DepthCrop", "DepthGaussianBlur", "DepthResize", "DepthNormalize"]
    depth = _depth()
    assert torch.equal(pipeline(_td(depth.clone()))["depth"], make_depth_pipeline("deploy")(_td(depth))["depth"])


def test_train_mode_has_all_seven_steps_in_paper_order():
    names = [type(t).__name__ for t in make_depth_pipeline("train")]
    assert names == [
        "DepthClip",
        "DepthContourArtifacts",
        "DepthCrop",
        "DepthRectangleArtifacts",
        "DepthGaussianBlur",
        "DepthResize",
        "DepthNormalize",
    ]


def test_disable_noise_leaves_only_clip_crop_resize_normalise():
    depth = _depth()
    train = make_depth_pipeline("train", seed=0)
    with disable_noise(train) as switched:
        assert len(switched) == 3
        out = train(_td(depth.clone()))["depth"]
    deterministic = make_depth_pipeline("deploy", deploy_blur_sigma=0)
    assert [type(t).__name__ for t in deterministic] == [
        "DepthClip", "DepthCrop", "DepthResize", "DepthNormalize"
    ]
    assert torch.equal(out, deterministic(_td(depth))["depth"])
    assert not torch.equal(train(_td(depth.clone()))["depth"], out)


@pytest.mark.parametrize(
    "step",
    [
        DepthContourArtifacts(prob=1.0),
        DepthRectangleArtifacts(prob=0.05),
        DepthGaussianBlur(sigma=(0.5, 2.0)),
    ],
    ids=lambda t: type(t).__name__,
)
def test_stochastic_steps_are_exact_identity_when_disabled(step):
    depth = _depth()
    with disable_noise(step):
        assert torch.equal(step(_td(depth.clone()))["depth"], depth)
    assert not torch.equal(step(_td(depth.clone()))["depth"], depth)


def test_seeded_pipeline_repeats_exactly_and_seeds_differ():
    depth = _depth((8,))
    a = make_depth_pipeline("train", seed=1)(_td(depth.clone()))["depth"]
    b = make_depth_pipeline("train", seed=1)(_td(depth.clone()))["depth"]
    c = make_depth_pipeline("train", seed=2)(_td(depth.clone()))["depth"]
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_any_leading_shape_and_out_keys_keep_the_raw_depth():
    depth = _depth((2, 3))
    td = TensorDict(camera=TensorDict(depth=depth.clone(), batch_size=[2, 3]), batch_size=[2, 3])
    pipeline = make_depth_pipeline("train", in_keys=("camera", "depth"), out_keys=("camera", "processed"), seed=0)
    out = pipeline(td)
    assert out["camera", "processed"].shape == (2, 3, 1, 58, 87)
    assert torch.equal(out["camera", "depth"], depth)
    # Unbatched single image.
    assert make_depth_pipeline("deploy")(TensorDict(depth=depth[0, 0]))["depth"].shape == (1, 58, 87)


def test_overrides_and_their_validation():
    pipeline = make_depth_pipeline("deploy", out_height=29, out_width=40, crop_left=0, crop_right=0)
    assert pipeline(_td(_depth()))["depth"].shape == (4, 1, 29, 40)
    with pytest.raises(ValueError, match="unknown depth pipeline overrides"):
        make_depth_pipeline("train", blur_sigma=1.0)
    with pytest.raises(ValueError, match="mode"):
        make_depth_pipeline("eval")
    with pytest.raises(ValueError, match="max_depth"):
        make_depth_pipeline("train", min_depth=2.0, max_depth=1.0)
    assert DepthPipelineConfig().resolved_deploy_blur_sigma == pytest.approx(1.05)


# --- the fused execution of DepthPipeline -------------------------------------------


def _one_by_one(steps, td):
    for step in steps:
        td = step(td)
    return td


@pytest.mark.parametrize("mode", ["train", "deploy"])
def test_pipeline_equals_its_steps_run_one_by_one(mode):
    depth = _depth((2, 5))
    pipeline = make_depth_pipeline(mode, seed=3, contour_prob=1.0, artifact_prob=0.01)
    assert isinstance(pipeline, DepthPipeline) and isinstance(pipeline.clone(), DepthPipeline)
    fused = pipeline(TensorDict(depth=depth.clone(), batch_size=[2, 5]))["depth"]
    reference = make_depth_pipeline(mode, seed=3, contour_prob=1.0, artifact_prob=0.01)
    stepwise = _one_by_one(list(reference), TensorDict(depth=depth.clone(), batch_size=[2, 5]))["depth"]
    assert fused.shape == stepwise.shape == (2, 5, 1, 58, 87)
    # Blur folded into the resize only changes the order of the float sums.
    torch.testing.assert_close(fused, stepwise, atol=2e-6, rtol=0)
    # Without noise a train pipeline has no blur left to fold: the same ops, bit for bit.
    with disable_noise(pipeline), disable_noise(reference):
        fused = pipeline(TensorDict(depth=depth.clone(), batch_size=[2, 5]))["depth"]
        stepwise = _one_by_one(list(reference), TensorDict(depth=depth.clone(), batch_size=[2, 5]))["depth"]
    if mode == "train":
        assert torch.equal(fused, stepwise)
    else:  # the fixed deploy blur stays on
        torch.testing.assert_close(fused, stepwise, atol=2e-6, rtol=0)


def test_fused_clip_contour_crop_is_exact():
    # Depth jumps right at the crop border: the contour needs the pixels just outside it.
    depth = _depth((12,))
    depth[..., :, 18:21] = 0.3
    depth[..., 103:106, :] = 2.9
    steps = make_depth_pipeline("train", seed=0, contour_prob=0.5)[:3]
    reference = make_depth_pipeline("train", seed=0, contour_prob=0.5)[:3]
    fused = DepthPipeline(*steps)(_td(depth.clone()))["depth"]
    stepwise = _one_by_one(list(reference), _td(depth.clone()))["depth"]
    assert fused.shape == (12, 1, 104, 135) and fused.is_contiguous()
    assert torch.equal(fused, stepwise)
    assert (fused == 3.0).flatten(1).any(1).any() and not torch.equal(fused, depth[..., :104, 20:155].clamp(0.15, 3.0))


def test_fused_blur_resize_matches_opencv_per_image():
    images = _depth((5,))[:, 0].clamp(0.15, 3.0).contiguous()
    blur = DepthGaussianBlur(sigma=(0.1, 2.0), seed=0)
    out = DepthPipeline(blur, DepthResize())(TensorDict(depth=images))["depth"]
    blur.set_seed(0)
    sigmas = 0.1 + 1.9 * torch.rand(5, generator=blur.generator("cpu"), dtype=torch.float64)
    for image, result, sigma in zip(images.numpy(), out.numpy(), sigmas.tolist()):
        blurred = cv2.GaussianBlur(image, (3, 3), sigma)
        expected = cv2.resize(blurred, (87, 58), interpolation=cv2.INTER_AREA)
        np.testing.assert_allclose(result, expected, rtol=0, atol=3e-6)


def test_fused_steps_report_missing_keys_and_bad_sizes():
    with pytest.raises(KeyError, match="depth"):
        DepthPipeline(DepthGaussianBlur(), DepthResize())(TensorDict(other=torch.zeros(1, 104, 135)))
    with pytest.raises(KeyError, match="depth"):
        make_depth_pipeline("train")(TensorDict(other=torch.zeros(1, 120, 160)))
    with pytest.raises(ValueError, match="only downsamples"):
        DepthPipeline(DepthGaussianBlur(), DepthResize())(TensorDict(depth=torch.zeros(1, 40, 50)))
    with pytest.raises(ValueError, match="left"):
        make_depth_pipeline("train", crop_left=156)(TensorDict(depth=torch.zeros(1, 120, 160)))


# --- each step alone ---------------------------------------------------------------


def test_contour_marks_both_sides_of_depth_jumps_only_in_chosen_images():
    depth = torch.ones(2000, 1, 8, 8)
    depth[..., 4:] = 2.5
    out = DepthContourArtifacts(prob=0.1, seed=0)(_td(depth))["depth"]
    changed = (out != depth).flatten(1).any(1)
    assert changed.float().mean().item() == pytest.approx(0.1, abs=0.03)
    chosen = out[changed]
    assert (chosen[..., 3:5] == 3.0).all()
    assert torch.equal(chosen[..., :3], depth[changed][..., :3]) and (chosen[..., 5:] == 2.5).all()
    # Below the threshold nothing changes.
    gentle = torch.linspace(0.2, 2.9, 8).expand(4, 1, 8, 8).contiguous()
    assert torch.equal(DepthContourArtifacts(prob=1.0)(_td(gentle))["depth"], gentle)


@pytest.mark.parametrize("cls", [DepthContourArtifacts, DepthRectangleArtifacts])
def test_artifact_steps_copy_their_input_unless_inplace(cls):
    depth = torch.ones(4, 1, 40, 40)
    depth[..., 20:] = 3.0
    source = depth.clone()
    out = cls(prob=1.0, fill_value=0.5)(_td(source))["depth"]
    assert torch.equal(source, depth) and not torch.equal(out, depth)
    view = source[..., 2:38, 3:37]  # a strided view, as the crop hands over
    out = cls(prob=1.0, fill_value=0.5, inplace=True)(_td(view))["depth"]
    assert out.data_ptr() == view.data_ptr() and torch.equal(out, view)
    assert not torch.equal(source, depth)
    assert torch.equal(source[..., :2, :], depth[..., :2, :])  # outside the view untouched


def test_crop_margins_and_errors():
    depth = torch.arange(120 * 160, dtype=torch.float32).view(1, 120, 160)
    out = DepthCrop()(TensorDict(depth=depth))["depth"]
    assert out.shape == (1, 104, 135)
    assert torch.equal(out, depth[:, 0:104, 20:155])
    with pytest.raises(ValueError, match="left"):
        DepthCrop(left=100, right=60)(TensorDict(depth=depth))
    with pytest.raises(ValueError, match="bottom"):
        DepthCrop(top=60, bottom=60)(TensorDict(depth=depth))
    with pytest.raises(ValueError, match="left"):
        DepthCrop(left=-1)
    # To another key: a copy, so that editing the crop never edits the raw image.
    td = DepthCrop(out_keys=["cropped"])(TensorDict(depth=depth.clone()))
    td["cropped"].zero_()
    assert torch.equal(td["depth"], depth)


def test_crop_larger_than_the_image_fails_on_the_env_spec(mock_env_cls):
    env = TransformedEnv(mock_env_cls(with_depth=True), DepthCrop(left=100, right=100))
    with pytest.raises(ValueError, match="left=100"):
        env.observation_spec


def test_rectangle_artifact_starts_and_sizes():
    positions = _bernoulli_positions(2_000_000, 0.001, torch.Generator().manual_seed(0), torch.device("cpu"))
    assert positions.numel() == pytest.approx(2000, abs=5 * 45)  # binomial std ~ 45
    assert torch.all(positions[1:] > positions[:-1])
    assert positions.float().mean().item() == pytest.approx(1e6, rel=0.05)

    # One start pixel, 1 x 1 rectangles: exactly that pixel, at the fill value.
    depth = torch.ones(1, 1, 50, 50)
    step = DepthRectangleArtifacts(prob=1.0, height_mean_std=(1.0, 0.0), width_mean_std=(1.0, 0.0), fill_value=0.5)
    assert (step(_td(depth))["depth"] == 0.5).all()
    # 3 x 5 rectangles (std 0) centred on their start pixel, cut at the border:
    # replay the start pixels from the same seed and paint them by hand.
    step = DepthRectangleArtifacts(prob=2e-3, height_mean_std=(3.0, 0.0), width_mean_std=(5.0, 0.0), seed=0)
    out = step(_td(torch.ones(2, 1, 60, 70)))["depth"]
    step.set_seed(0)
    starts = _bernoulli_positions(out.numel(), 2e-3, step.generator("cpu"), torch.device("cpu"))
    assert starts.numel() > 5
    expected = torch.ones(2, 1, 60, 70)
    for start in starts.tolist():
        image, pixel = divmod(start, 60 * 70)
        row, col = divmod(pixel, 70)
        expected[image, 0, max(row - 1, 0) : row + 2, max(col - 2, 0) : col + 3] = 3.0
    assert torch.equal(out, expected)


def test_rectangles_of_mixed_sizes_are_painted_exactly():
    # The paper's N(3, 3) sizes (rectangles are painted a size class at a time):
    # replay the draws and paint each rectangle by hand.
    step = DepthRectangleArtifacts(prob=3e-3, seed=1)
    out = step(_td(torch.ones(3, 1, 60, 70)))["depth"]
    step.set_seed(1)
    generator = step.generator("cpu")
    starts = _bernoulli_positions(out.numel(), 3e-3, generator, torch.device("cpu"))
    sizes = torch.round(3.0 + 3.0 * torch.randn(2, starts.numel(), generator=generator, dtype=torch.float64))
    heights, widths = sizes.clamp_min(0).long().tolist()
    assert len(set(heights)) > 4  # several size classes
    expected = torch.ones(3, 1, 60, 70)
    for start, h, w in zip(starts.tolist(), heights, widths):
        image, pixel = divmod(start, 60 * 70)
        row, col = divmod(pixel, 70)
        top, left = max(row - h // 2, 0), max(col - w // 2, 0)
        expected[image, 0, top : max(row - h // 2 + h, 0), left : max(col - w // 2 + w, 0)] = 3.0
    assert torch.equal(out, expected)


def test_rectangle_artifact_paper_rate_on_a_batch():
    depth = torch.ones(64, 1, 104, 135)
    out = DepthRectangleArtifacts(seed=0)(_td(depth))["depth"]
    fraction = (out == 3.0).float().mean().item()
    # ~0.001 starts per pixel, each about E[round(N(3,3))^+]^2 ~ 12 px before overlaps and cuts.
    assert 0.003 < fraction < 0.03


def test_blur_fixed_sigma_is_deterministic_and_stays_on_under_disable_noise():
    depth = _depth()
    blur = DepthGaussianBlur(sigma=1.0)
    with disable_noise(blur):
        inside = blur(_td(depth.clone()))["depth"]
    assert torch.equal(inside, blur(_td(depth.clone()))["depth"])
    assert not torch.equal(inside, depth)


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: DepthGaussianBlur(kernel_size=4), "odd"),
        (lambda: DepthGaussianBlur(sigma=(2.0, 1.0)), "sigma"),
        (lambda: DepthGaussianBlur(sigma=-1.0), "sigma"),
        (lambda: DepthContourArtifacts(prob=1.1), "prob"),
        (lambda: DepthContourArtifacts(threshold=-1.0), "threshold"),
        (lambda: DepthRectangleArtifacts(prob=-0.1), "prob"),
        (lambda: DepthRectangleArtifacts(height_mean_std=(3.0, -1.0)), "height_mean_std"),
        (lambda: DepthResize(height=0), "height"),
        (lambda: DepthNormalize(min_depth=3.0, max_depth=1.0), "max_depth"),
    ],
)
def test_steps_reject_bad_parameters(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def test_resize_refuses_to_upsample():
    with pytest.raises(ValueError, match="only downsamples"):
        DepthResize(200, 300)(TensorDict(depth=torch.zeros(1, 120, 160)))


def test_normalise_maps_clip_bounds_to_half_range():
    out = DepthNormalize()(TensorDict(depth=torch.tensor([0.15, 1.575, 3.0])))["depth"]
    assert out.tolist() == pytest.approx([-0.5, 0.0, 0.5], abs=1e-7)


# --- in an env ------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["train", "deploy"])
def test_pipeline_in_env_passes_check_env_specs_and_applies_on_reset(mock_env_cls, mode):
    env = TransformedEnv(
        mock_env_cls(num_envs=2, with_depth=True),
        make_depth_pipeline(mode, out_keys=["depth_processed"], seed=0),
    )
    check_env_specs(env)
    spec = env.observation_spec["depth_processed"]
    assert spec.shape == (2, 1, 58, 87)
    assert isinstance(spec, Bounded)
    assert spec.space.low.max() == -0.5 and spec.space.high.min() == 0.5
    assert env.observation_spec["depth"].shape == (2, *RAW_SHAPE)
    reset = env.reset()
    assert reset["depth_processed"].shape == (2, 1, 58, 87)
    rollout = env.rollout(3)
    assert rollout["next", "depth_processed"].shape == (2, 3, 1, 58, 87)
    assert rollout["next", "depth_processed"].abs().max() <= 0.5


def test_each_step_alone_transforms_the_spec(mock_env_cls):
    for step, shape in [
        (DepthCrop(), (2, 1, 104, 135)),
        (DepthResize(), (2, 1, 58, 87)),
        (DepthContourArtifacts(), (2, *RAW_SHAPE)),
        (DepthRectangleArtifacts(), (2, *RAW_SHAPE)),
        (DepthGaussianBlur(), (2, *RAW_SHAPE)),
        (DepthNormalize(), (2, *RAW_SHAPE)),
        (ClipTransform(in_keys=["depth"], low=0.15, high=3.0), (2, *RAW_SHAPE)),
    ]:
        env = TransformedEnv(mock_env_cls(num_envs=2, with_depth=True), step)
        assert env.observation_spec["depth"].shape == shape, type(step).__name__
        check_env_specs(env)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_pipeline_on_cuda_matches_cpu_in_deploy_mode():
    depth = _depth((8,))
    cpu = make_depth_pipeline("deploy")(_td(depth.clone()))["depth"]
    gpu = make_depth_pipeline("deploy").to("cuda")(_td(depth.cuda()))["depth"]
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-5, rtol=0)
    train = make_depth_pipeline("train", seed=0).to("cuda")(_td(depth.cuda()))["depth"]
    assert train.device.type == "cuda" and train.shape == (8, 1, 58, 87)


# --- issue 24: one rule for a pixel without a measurement ---------------------------


@pytest.mark.parametrize("mode", ["train", "deploy"])
def test_a_nan_or_infinite_pixel_reads_as_far_as_the_deployed_pipeline_reads_it(mode):
    depth = _depth((2,))
    holes = depth.clone()
    holes[0, 0, 50, 60], holes[0, 0, 70, 80], holes[1, 0, 60, 70] = float("nan"), float("-inf"), float("inf")
    far = depth.clone()
    far[0, 0, 50, 60] = far[0, 0, 70, 80] = far[1, 0, 60, 70] = 3.0
    pipeline = make_depth_pipeline(mode, seed=0)
    with disable_noise(pipeline):
        out, expected = pipeline(_td(holes))["depth"], pipeline(_td(far))["depth"]
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, expected, rtol=0, atol=0)
    for frame, result in zip(holes[:, 0].numpy(), make_depth_pipeline("deploy")(_td(holes))["depth"][:, 0].numpy()):
        np.testing.assert_allclose(result, process_depth_frame(frame), rtol=0, atol=3e-6)
