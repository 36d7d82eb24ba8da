"""PyTorch eager reference timing of the RS-Net network (224² input, seeded-v1 weights).

    python python/bench_torch.py --batch 8 --iters 10           # CPU, all cores
    python python/bench_torch.py --batch 32 --iters 50 --cuda   # GPU, TF32 off
    python python/bench_torch.py --engine onnxruntime --threads 2  # the module exported to ONNX
    python python/bench_torch.py --engine openvino --precision bf16 --threads 2

--engine onnxruntime|openvino exports the same module (same seeded weights, same input) to
ONNX once per run (in a temporary directory) and times that engine; OpenVINO runs with the
LATENCY hint and its inference precision f32 or bf16 (AMX where the CPU has it).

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
    ap.add_argument("--engine", choices=["torch", "onnxruntime", "openvino"], default="torch")
    ap.add_argument("--precision", choices=["f32", "bf16"], default="f32",
                    help="openvino only: inference precision hint")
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

    if args.engine != "torch":
        return bench_exported(args, model, x, gflop)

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


def bench_exported(args, model, x, gflop):
    """Exports `model` to ONNX and times ONNX Runtime or OpenVINO on `x` (median of rounds)."""
    import tempfile

    import numpy as np

    class Spectrum(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, inp):
            return self.m(inp)["spectrum"]

    xn = x.cpu().numpy()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "rsnet.onnx")
        with torch.no_grad():
            ref = model(x.cpu())["spectrum"].numpy()
            torch.onnx.export(Spectrum(model.cpu()).eval(), (x.cpu(),), path,
                              input_names=["input"], output_names=["spectrum"],
                              opset_version=17, dynamo=False)
        if args.engine == "onnxruntime":
            import onnxruntime as ort
            so = ort.SessionOptions()
            so.intra_op_num_threads = args.threads
            so.inter_op_num_threads = 1
            sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
            run = lambda: sess.run(None, {"input": xn})[0]  # noqa: E731
            version, impl = ort.__version__, "onnxruntime-cpu-" + args.precision
        else:
            import openvino as ov
            core = ov.Core()
            cfg = {"INFERENCE_NUM_THREADS": args.threads, "PERFORMANCE_HINT": "LATENCY",
                   "INFERENCE_PRECISION_HINT": "bf16" if args.precision == "bf16" else "f32"}
            compiled = core.compile_model(core.read_model(path), "CPU", cfg)
            req = compiled.create_infer_request()
            run = lambda: req.infer({0: xn})[compiled.output(0)]  # noqa: E731
            version, impl = ov.__version__, "openvino-cpu-" + args.precision
        for _ in range(args.warmup):
            out = run()
        times = []
        for _ in range(args.iters):
            t0 = time.perf_counter()
            out = run()
            times.append(time.perf_counter() - t0)
    times.sort()
    med = times[len(times) // 2]
    err = float(np.abs(out - ref).max() / np.abs(ref).max())
    print(json.dumps({
        "what": "network", "impl": impl, "version": version, "batch": args.batch,
        "input_size": args.input_size, "iters": args.iters, "threads": args.threads,
        "patches_per_s": args.batch / med, "ms_per_batch": med * 1e3,
        "gflop_per_patch": round(gflop, 4), "gflop_per_s": gflop * args.batch / med,
        "spectrum_err_vs_torch_f32": err,
    }))


if __name__ == "__main__":
    main()
