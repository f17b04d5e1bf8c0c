"""Inference time of the five actors of paper Table I (its last column).

For each actor: ``--repeats`` forward passes at batch ``--batch`` (6000) without
gradients, each timed from the call until the action mean is on the CPU. Prints the
parameters (total, active), mean and median ms per pass, and the ratios MoE/mlp_xl and
MoE/mlp_large. The actors are timed in rounds (one pass of each per round, in a new
seeded order every round) so that load from other processes on a shared machine affects
all of them alike; medians, and the median of the per-round ratios ("paired"), are the
robust figures there.

The MoE's gating matrices start at zero, which routes every token to the same four
experts (ties). A trained router spreads tokens over experts, so by default ``w_gate``
is drawn from N(0, ``--gate-std``) to emulate one; ``--gate-std 0`` times the
zero-initialised router instead.

OpenMP threads busy-wait at every barrier by default; on a CPU shared with other
processes that spinning steals the cores the other threads need, and an MoE pass (about
30 parallel kernels against 7 for an MLP) pays it at each kernel. Measured on the
shared 2-core development machine (medians, 15-30 passes, noisy): 2-2.5x faster passes
for all actors and MoE/mlp_large from about 1.9-2.0 to 1.15-1.3 with
``OMP_WAIT_POLICY=PASSIVE``. The script therefore sets it unless
the environment already does (it must be set before torch starts its thread pool);
run with ``OMP_WAIT_POLICY=ACTIVE`` to time the default.

Paper anchor (RTX 2060): MoE 4.2 ms, small 0.9, medium 1.6, large 2.6, xl 4.8:
MoE/mlp_xl 0.875, MoE/mlp_large 1.62.

Usage::

    python recipes/benchmark_inference.py                    # CPU, and CUDA if present
    python recipes/benchmark_inference.py --repeats 50       # quick look
    python recipes/benchmark_inference.py --device cuda --profile
"""

from __future__ import annotations

import os

# Before torch is imported: see the module docstring.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import random  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from parkour_torchrl.layout import ACTOR_INPUT_DIM  # noqa: E402
from parkour_torchrl.modules import ACTOR_NAMES, MoEActorNet, count_parameters, make_actor_net

PAPER_MS = {"moe": 4.2, "mlp_small": 0.9, "mlp_medium": 1.6, "mlp_large": 2.6, "mlp_xl": 4.8}


def _forward_to_cpu(net: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    out = net(x)
    loc = out[0] if isinstance(out, tuple) else out
    return loc.cpu()  # a device->host copy also waits for the GPU


def build_actors(device: torch.device, gate_std: float, seed: int) -> dict[str, torch.nn.Module]:
    torch.manual_seed(seed)
    nets = {}
    for name in ACTOR_NAMES:
        net = make_actor_net(name).to(device).eval()
        if isinstance(net, MoEActorNet) and gate_std > 0:
            with torch.no_grad():
                net.moe.w_gate.normal_(0.0, gate_std)
        nets[name] = net
    return nets


def benchmark(device: torch.device, batch: int, repeats: int, warmup: int, gate_std: float, seed: int):
    nets = build_actors(device, gate_std, seed)
    x = torch.randn(batch, ACTOR_INPUT_DIM, device=device, generator=None)
    times = {name: [] for name in nets}
    with torch.inference_mode():
        for _ in range(warmup):
            for net in nets.values():
                _forward_to_cpu(net, x)
        order = list(nets)
        shuffler = random.Random(seed)
        for _ in range(repeats):
            # a new order every round: each pass's caches and allocator state depend on
            # the actor that ran before it (measured: the MoE pass 10 ms faster after
            # another MoE than after mlp_xl), so no actor always follows the same one
            shuffler.shuffle(order)
            for name in order:
                start = time.perf_counter()
                _forward_to_cpu(nets[name], x)
                times[name].append(time.perf_counter() - start)
    if isinstance(nets["moe"], MoEActorNet):
        with torch.inference_mode():
            _, gates, _, _ = nets["moe"](x)
        share = (gates > 0).float().mean(0)
        usage = f"tokens per expert (share of batch): min {share.min():.2f}, max {share.max():.2f}"
    else:
        usage = ""
    return nets, times, usage


def profile(nets: dict[str, torch.nn.Module], device: torch.device, batch: int, rows: int = 12) -> None:
    from torch.profiler import ProfilerActivity, profile as torch_profile

    x = torch.randn(batch, ACTOR_INPUT_DIM, device=device)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    sort_by = "self_cuda_time_total" if device.type == "cuda" else "self_cpu_time_total"
    with torch.inference_mode():
        for name in ("moe", "mlp_large"):
            for _ in range(3):
                _forward_to_cpu(nets[name], x)
            with torch_profile(activities=activities) as prof:
                for _ in range(10):
                    _forward_to_cpu(nets[name], x)
            print(f"\nprofile of {name} (10 passes):")
            print(prof.key_averages().table(sort_by=sort_by, row_limit=rows))


def report(device: torch.device, nets, times, usage: str, batch: int) -> None:
    if device.type == "cuda":
        where = torch.cuda.get_device_name(device)
    else:
        where = f"{torch.get_num_threads()} threads, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}"
    print(f"\ndevice {device} ({where}), batch {batch}, float32, {len(times['moe'])} timed passes per actor")
    print(f"{'actor':<12}{'total':>10}{'active':>10}{'mean ms':>10}{'median ms':>11}{'min ms':>9}{'paper ms':>10}")
    stats = {}
    for name, samples in times.items():
        total, active = count_parameters(nets[name])
        ms = [1e3 * s for s in samples]
        stats[name] = (statistics.fmean(ms), statistics.median(ms))
        print(f"{name:<12}{total / 1e6:>9.3f}M{active / 1e6:>9.3f}M{stats[name][0]:>10.2f}{stats[name][1]:>11.2f}"
              f"{min(ms):>9.2f}{PAPER_MS[name]:>10.1f}")
    for other, paper in (("mlp_xl", 4.2 / 4.8), ("mlp_large", 4.2 / 2.6)):
        mean_ratio = stats["moe"][0] / stats[other][0]
        median_ratio = stats["moe"][1] / stats[other][1]
        # the ratio within each round, whose passes ran within a second of each other,
        # is immune to the machine's speed drifting over the run
        paired = statistics.median(m / o for m, o in zip(times["moe"], times[other]))
        print(f"MoE/{other:<10} mean {mean_ratio:.3f}   median {median_ratio:.3f}   paired median {paired:.3f}"
              f"   (paper, RTX 2060: {paper:.3f})")
    if usage:
        print(usage)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="auto", help="cpu, cuda, or auto (cpu, then cuda when present)")
    parser.add_argument("--batch", type=int, default=6000)
    parser.add_argument("--repeats", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--threads", type=int, default=0, help="CPU threads; 0 keeps torch's default (all cores)")
    parser.add_argument("--gate-std", type=float, default=0.1, help="std of the emulated trained router (0: zero init)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="also print a torch.profiler table per device")
    args = parser.parse_args(argv)
    for name in ("batch", "repeats"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device == "auto":
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    elif args.device in ("cpu", "cuda"):
        if args.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("--device cuda asked for but torch.cuda.is_available() is False")
        devices = [args.device]
    else:
        raise ValueError(f"--device must be cpu, cuda or auto, got {args.device!r}")
    for device_name in devices:
        device = torch.device(device_name)
        nets, times, usage = benchmark(device, args.batch, args.repeats, args.warmup, args.gate_std, args.seed)
        report(device, nets, times, usage, args.batch)
        if args.profile:
            profile(nets, device, args.batch)


if __name__ == "__main__":
    main()
