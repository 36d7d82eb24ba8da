"""PyTorch eager reference timing of the RS-Net network (224² input, seeded-v1 weights).

    python python/bench_torch.py --batch 8 --iters 10           # CPU, all cores
    python python/bench_torch.py --batch 32 --iters 50 --cuda   # GPU, TF32 off

Prints one JSON line.
"""
import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from rsnet_ref import RSNet, seeded_state_dict, seeded_input  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--input-size", type=int, default=224)
    ap.add_argument("--heads", action="store_true", help="also run terrain (4) + friction heads")
    ap.add_argument("--cuda", action="store_true")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    dev = torch.device("cuda" if args.cuda else "cpu")
    if args.cuda:
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
    model = RSNet(args.input_size, 4 if args.heads else None, friction=args.heads).eval()
    seeded_state_dict(model, 1234)
    model = model.to(dev)
    x = seeded_input((args.batch, 3, args.input_size, args.input_size), 99).to(dev)

    flops = [0]

    def hook(mod, inp, out):
        if isinstance(mod, torch.nn.Conv2d):
            k = mod.in_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1]
            flops[0] += 2 * k * out[0].numel()
        else:
            flops[0] += 2 * mod.in_features * out[0].numel()

    hooks = [m.register_forward_hook(hook) for m in model.modules()
             if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    with torch.inference_mode():
        model(x[:1])
    for h in hooks:
        h.remove()
    gflop = flops[0] / 1e9  # conv + linear only, per patch

    def sync():
        if args.cuda:
            torch.cuda.synchronize()

    with torch.inference_mode():
        for _ in range(args.warmup):
            model(x)
        sync()
        t0 = time.perf_counter()
        for _ in range(args.iters):
            out = model(x)
        sync()
        dt = time.perf_counter() - t0
    assert torch.isfinite(out["spectrum"]).all()
    ms = dt / args.iters * 1e3
    rec = {
        "what": "network",
        "impl": "pytorch-cuda-eager" if args.cuda else "pytorch-cpu-eager",
        "torch": torch.__version__,
        "batch": args.batch,
        "input_size": args.input_size,
        "heads": args.heads,
        "iters": args.iters,
        "patches_per_s": args.batch * args.iters / dt,
        "ms_per_batch": ms,
        "threads": torch.get_num_threads(),
        "gflop_per_patch": round(gflop, 4),
        "gflop_per_s": gflop * args.batch * args.iters / dt,
    }
    if args.cuda:
        rec["device"] = torch.cuda.get_device_name(0)
        rec["tf32"] = False
    print(json.dumps(rec))


if __name__ == "__main__":
    main()
