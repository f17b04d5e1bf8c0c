"""Time the train-mode depth pipeline on a (256, 1, 120, 160) batch (target: under 20 ms on CPU).

Prints the median and quartiles of the wall-clock time of the whole pipeline
(``make_depth_pipeline``, whose ``DepthPipeline`` runs clip + contour + crop
and blur + resize fused), of each step run alone, and of the two fused pairs,
on the device given (CPU by default), with the median process CPU time
(summed over threads). Timings on a shared machine are noisy: quote the
median, with the thread count and OpenMP wait policy printed beside it.

``OMP_WAIT_POLICY`` defaults to ``PASSIVE`` here (set before torch is
imported): spinning OpenMP threads steal the core from other processes on a
shared box, and a sleeping pool wakes fast enough for these ~ms kernels.

    python recipes/benchmark_depth.py [--batch 256] [--repeats 30] [--device cpu] [--threads N]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from parkour_torchrl import layout  # noqa: E402
from parkour_torchrl.transforms import DepthPipelineConfig, make_depth_pipeline, process_depth_frame  # noqa: E402
from parkour_torchrl.transforms.depth import DepthPipeline  # noqa: E402


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time(fn, repeats: int, device: torch.device) -> tuple[list[float], list[float]]:
    """Wall-clock and process CPU times (ms) of ``repeats`` calls after two warm-ups."""
    fn()  # warm-up: allocator, lazily built matrices, generators
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        _synchronize(device)
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        _synchronize(device)
        wall.append((time.perf_counter() - start) * 1e3)
        cpu.append((time.process_time() - start_cpu) * 1e3)
    return wall, cpu


def _summary(times: tuple[list[float], list[float]]) -> str:
    wall, cpu = times
    q1, median, q3 = statistics.quantiles(wall, n=4)
    # CPU time summed over threads: on a loaded machine it moves less than wall time.
    return f"wall median {median:7.2f} ms (q1 {q1:6.2f}, q3 {q3:6.2f})  cpu median {statistics.median(cpu):7.2f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)

    generator = torch.Generator().manual_seed(0)
    shape = (args.batch, 1, layout.DEPTH_HEIGHT, layout.DEPTH_WIDTH)
    # Metric depth with some structure: a floor ramp plus noise, beyond both clip bounds.
    rows = torch.linspace(3.5, 0.1, layout.DEPTH_HEIGHT)[:, None].expand(shape[-2:])
    depth = (rows + 0.3 * torch.rand(shape, generator=generator)).to(device)
    pipeline = make_depth_pipeline("train", seed=0).to(device)

    def run(p):
        return lambda: p(TensorDict(depth=depth, batch_size=[args.batch], device=device))

    print(
        f"device={device} threads={torch.get_num_threads()} "
        f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')} batch={shape} repeats={args.repeats}"
    )
    print(f"{'train pipeline':30s}{_summary(_time(run(pipeline), args.repeats, device))}")
    deploy = make_depth_pipeline("deploy").to(device)
    print(f"{'deploy pipeline':30s}{_summary(_time(run(deploy), args.repeats, device))}")
    if device.type == "cpu":
        frames = depth[:, 0].numpy()
        config = DepthPipelineConfig()
        per_frame = _time(lambda: [process_depth_frame(f, config) for f in frames], max(3, args.repeats // 5), device)
        print(f"{'deploy, OpenCV per frame':30s}{_summary(per_frame)}  (numpy loop over the batch, reference)")

    # Each step alone, timed on the output of the previous one (the in-place
    # artifact steps keep painting the same input: same cost per call), then
    # the pairs the pipeline fuses.
    steps = list(pipeline)
    inputs = []
    data = TensorDict(depth=depth, batch_size=[args.batch], device=device)
    for step in steps:
        inputs.append(data)
        step_input = data.clone(recurse=False)
        times = _time(lambda: step(step_input.clone(recurse=False)), args.repeats, device)
        print(f"  {type(step).__name__:28s}{_summary(times)}")
        data = step(data.clone(recurse=False))
    names = [type(step).__name__ for step in steps]
    for first, count, label in [("ClipTransform", 3, "fused clip+contour+crop"), ("DepthGaussianBlur", 2, "fused blur+resize")]:
        if first in names:
            start = names.index(first)
            fused = DepthPipeline(*(step.clone() for step in steps[start : start + count]))
            fused_input = inputs[start]
            print(f"  {label:28s}{_summary(_time(lambda: fused(fused_input.clone(recurse=False)), args.repeats, device))}")
    print(f"output {tuple(data['depth'].shape)} range [{data['depth'].min():.3f}, {data['depth'].max():.3f}]")


if __name__ == "__main__":
    main()
