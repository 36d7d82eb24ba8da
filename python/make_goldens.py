"""Regenerate every golden file under tests/data/ (deterministic).

    python python/make_goldens.py            # writes into tests/data/
    python python/make_goldens.py --out DIR  # writes elsewhere (e.g. to diff a rerun)
"""
import argparse
import gzip
import io
import json
import os
import sys

import numpy as np
import torch
from PIL import Image
from safetensors import safe_open

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import seeded  # noqa: E402
import rsnet_ref  # noqa: E402
from rsnet_ref import RSNet, seeded_state_dict, seeded_input, preprocess  # noqa: E402

SEED = 1234
INPUT_SEED = 99
LABELS = ["asphalt", "grass", "sand", "tile"]

# Keys after denseblock2 are not used by RS-Net. The tiny checkpoint keeps only these few of
# them (so that loaders are tested on ignoring extra keys) to stay small.
UNUSED_KEPT_PREFIXES = ("backbone.transition2.norm.", "backbone.norm5.",
                        "backbone.denseblock3.denselayer1.")
USED_PREFIXES = ("backbone.conv0.", "backbone.norm0.", "backbone.denseblock1.",
                 "backbone.transition1.", "backbone.denseblock2.")


def meta(input_size, labels, friction):
    return {
        "seed": str(SEED),
        "input_size": str(input_size),
        "labels": ",".join(labels) if labels else "",
        "friction": "1" if friction else "0",
        "generator": "seeded-v1",
        "input_seed": str(INPUT_SEED),
        "torch": torch.__version__,
    }


def save(path, tensors, metadata):
    """Write a safetensors file (all F32) byte-deterministically.

    safetensors.torch.save_file writes the same format but orders the __metadata__ entries
    differently from run to run (a Rust HashMap), so the file is written here with sorted
    keys and checked by reading it back with the safetensors library.
    """
    tensors = {k: v.detach().to(torch.float32).contiguous() for k, v in sorted(tensors.items())}
    header = {"__metadata__": {k: str(metadata[k]) for k in sorted(metadata)}}
    blobs, off = [], 0
    for k, v in tensors.items():
        b = v.numpy().astype("<f4", copy=False).tobytes(order="C")
        header[k] = {"dtype": "F32", "shape": list(v.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header, separators=(",", ":")).encode("utf-8")
    h += b" " * (-len(h) % 8)
    with open(path, "wb") as f:
        f.write(len(h).to_bytes(8, "little"))
        f.write(h)
        for b in blobs:
            f.write(b)
    with safe_open(path, framework="pt") as f:
        assert f.metadata() == header["__metadata__"]
        for k, v in tensors.items():
            assert torch.equal(f.get_tensor(k), v), k
    return tensors


def run(model, x, names):
    with torch.inference_mode():
        o = model.forward_all(x)
    o["input"] = x
    return {k: o[k] for k in names}


def stats(name, tensors, report):
    for k, v in tensors.items():
        a = v.abs()
        report.append({
            "file": name, "tensor": k, "shape": list(v.shape),
            "max_abs": float(a.max()), "mean_abs": float(a.mean()),
            "frac_pos": float((v > 0).float().mean()),
            "nan": bool(torch.isnan(v).any()),
        })


def make_image(w, h):
    """Deterministic RGB8 test image: smooth gradients plus high-frequency patterns."""
    y, x = np.mgrid[0:h, 0:w].astype(np.int64)
    r = (x * 255) // max(w - 1, 1)
    g = (y * 255) // max(h - 1, 1)
    b = ((x + y) * 127) // max(w + h - 2, 1)
    checker = ((x // 2 + y // 2) % 2) * 60 - 30  # period-4 checkerboard
    stripes = ((x * 7 + y * 3) % 5) * 12 - 24  # fine diagonal stripes
    r = r + checker
    g = g + stripes
    b = b + 64 + ((x % 3 == 0) * 90) - ((y % 2) * 40)
    img = np.stack([r, g, b], -1).clip(0, 255).astype(np.uint8)
    return Image.fromarray(img, "RGB")


def probe():
    def first5(key, shape):
        v = seeded.seeded_value(key, shape, SEED).reshape(-1)[:5]
        return {
            "shape": list(shape),
            "fnv1a32": "0x%08x" % seeded.fnv1a32(key),
            "hex": ["0x%08x" % int(b) for b in v.view(np.uint32)],
            "values": [float(f) for f in v],
        }
    inp = seeded_input((5,), INPUT_SEED).numpy()
    return {
        "generator": "seeded-v1",
        "seed": SEED,
        "checks": {
            "mix32(1)": "0x%08x" % seeded.mix32(1),
            "fnv1a32(\"a\")": "0x%08x" % seeded.fnv1a32("a"),
            "fnv1a32(\"\")": "0x%08x" % seeded.fnv1a32(""),
            "hash4(0,0,0,0)": "0x%08x" % seeded.hash4(0, 0, 0, 0),
            "hash4(1234,fnv1a32(\"fc2.bias\"),0,0)": "0x%08x" % seeded.hash4(SEED, seeded.fnv1a32("fc2.bias"), 0, 0),
        },
        "tensors": {
            "backbone.conv0.weight": first5("backbone.conv0.weight", (64, 3, 7, 7)),
            "backbone.norm0.running_var": first5("backbone.norm0.running_var", (64,)),
            "fc2.bias": first5("fc2.bias", (1550,)),
            "head_terrain.6.weight": first5("head_terrain.6.weight", (4, 128)),
        },
        "input_seed99_first5": {
            "hex": ["0x%08x" % int(b) for b in inp.view(np.uint32)],
            "values": [float(f) for f in inp],
        },
    }


def tiny_checkpoint_bytes(sd16):
    buf = io.BytesIO()
    torch.save({"state_dict": {"module." + k: v for k, v in sd16.items()}, "epoch": 3}, buf)
    raw = buf.getvalue()
    out = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=out, compresslevel=9, mtime=0) as f:
        f.write(raw)
    return out.getvalue()


def ood_fit_golden(n_per_class=24, classes=4, probes=16, var_kept=0.9):
    """Synthetic x_f statistics with class structure (low-rank class means + correlated noise),
    train.py's ood_stats fitted on them and its scores of the fitting and of probe rows."""
    from train import ood_score, ood_stats

    g = np.random.default_rng(5)
    d = 320  # rsnet::model::config::XF_STATS
    basis = g.normal(0, 1, (12, d))
    means = g.normal(0, 2, (classes, 12)) @ basis
    mix = g.normal(0, 1, (d, d)) * 0.05 + np.eye(d)
    n = n_per_class * classes
    cls = np.repeat(np.arange(classes), n_per_class)
    noise = g.normal(0, 1, (n, 12)) @ basis + g.normal(0, 0.3, (n, d))
    fit = (means[cls] + noise @ mix + 5.0).astype(np.float32)
    probe = (g.normal(0, 3, (probes, 12)) @ basis + g.normal(0, 0.3, (probes, d)) + 5.0).astype(np.float32)
    st = ood_stats(fit, cls, ["c%d" % i for i in range(classes)], var_kept=var_kept)
    tensors = {"features_fit": torch.from_numpy(fit), "classes": torch.from_numpy(cls.astype(np.float32)),
               "features_probe": torch.from_numpy(probe),
               "scores_fit": torch.from_numpy(ood_score(st, fit).astype(np.float32)),
               "scores_probe": torch.from_numpy(ood_score(st, probe).astype(np.float32))}
    return tensors, {"k": st["k"], "var_kept": var_kept, "train_p95": repr(st["train_p95"]),
                     "train_p99": repr(st["train_p99"]), "classes": classes}


def main():
    ap = argparse.ArgumentParser()
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "data"))
    args = ap.parse_args()
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    torch.manual_seed(0)
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    report = []

    # --- golden_64: both heads, batch 2
    m64 = RSNet(64, LABELS, friction=True).eval()
    sd64 = seeded_state_dict(m64, SEED)
    x64 = seeded_input((2, 3, 64, 64), INPUT_SEED)
    names64 = ["input", "stem", "x8", "xf", "spectrum", "terrain_probs", "friction"]
    t = save(os.path.join(out, "golden_64.safetensors"), run(m64, x64, names64),
             meta(64, LABELS, True))
    stats("golden_64", t, report)

    # --- golden_224: no heads, batch 1
    m224 = RSNet(224, None, friction=False).eval()
    seeded_state_dict(m224, SEED)
    x224 = seeded_input((1, 3, 224, 224), INPUT_SEED)
    t = save(os.path.join(out, "golden_224.safetensors"),
             run(m224, x224, ["input", "stem", "x8", "xf", "spectrum"]), meta(224, None, False))
    stats("golden_224", t, report)
    del m224

    # --- tiny checkpoint (float16), input 64, both heads
    sd16 = {}
    for k, v in sd64.items():
        if not (k.startswith(USED_PREFIXES) or k.startswith(UNUSED_KEPT_PREFIXES)
                or not k.startswith("backbone.")):
            continue
        sd16[k] = v.clone() if not v.is_floating_point() else v.to(torch.float16)
    with open(os.path.join(out, "tiny_checkpoint.pth.gz"), "wb") as f:
        f.write(tiny_checkpoint_bytes(sd16))
    mt = RSNet(64, LABELS, friction=True).eval()
    sdt = {k: (sd16[k].to(torch.float32) if sd16[k].is_floating_point() else sd16[k])
           if k in sd16 else v for k, v in sd64.items()}
    mt.load_state_dict(sdt, strict=True)
    t = save(os.path.join(out, "golden_tiny_pth.safetensors"),
             run(mt, x64, ["input", "spectrum", "terrain_probs", "friction"]),
             meta(64, LABELS, True) | {"weights": "tiny_checkpoint.pth.gz (float16 -> float32)"})
    stats("golden_tiny_pth", t, report)

    # --- preprocessing
    big = make_image(83, 57)
    small = make_image(20, 13)
    big.save(os.path.join(out, "preprocess_src.png"), optimize=False)
    small.save(os.path.join(out, "preprocess_small_src.png"), optimize=False)
    down = preprocess(Image.open(os.path.join(out, "preprocess_src.png")), 64)
    up = preprocess(Image.open(os.path.join(out, "preprocess_small_src.png")), 64)
    t = save(os.path.join(out, "golden_preprocess.safetensors"), {"down64": down, "up64": up},
             {"resize": "torchvision resize bilinear antialias=True", "mean": "0.5", "std": "0.5",
              "torch": torch.__version__})
    stats("golden_preprocess", t, report)

    # --- OOD statistics fit (src/ood.rs OodStats::fit vs train.py ood_stats)
    t = save(os.path.join(out, "golden_ood_fit.safetensors"), *ood_fit_golden())
    stats("golden_ood_fit", t, report)

    # --- probe
    with open(os.path.join(out, "seeded_probe.json"), "w") as f:
        json.dump(probe(), f, indent=1, sort_keys=False)
        f.write("\n")

    for r in report:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
