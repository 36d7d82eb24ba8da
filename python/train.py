"""Train RS-Net on the stand-in dataset (SPEC.md §1 training, paper §III-B).

Stage 1, spectral pretraining: L_spec (lr 1e-3), reduce/fc only.
Stage 2, heads: the task heads alone on the pretrained spectra (L_task, lr 1e-3).
Stage 3, joint training: L = α·L_task + (1-α)·W·L_spec, α = 0.7 (the paper's), with
L_task = cross-entropy (terrain head) + relative L1 |μ̂ − μ|/μ (friction head, --friction-loss:
a friction-cone controller's cone is μ̂·f_z, so what makes a foot slip is the ratio μ̂/μ, and
plain L1 weighs a 0.1 error on a μ = 0.10 plate like one on asphalt), at lr 2e-4, training
reduce1 (--reduce1 train) and the last 4 dense layers of the backbone's block 2
(--train-layers 4) with the rest. W = 300 (--joint-spec-weight) scales L_spec (≈0.005 after
pretraining) to the task term's size (≈1): with W = 1 the task gradient is ~200× the
spectral one and the joint stage rewrites the spectra for the classifier (validation MSE
0.0045 → 0.0072 in the previous bundle; 0.0048 → 0.0069 in one joint epoch with W = 30 here,
0.0048 → 0.0051 with W = 300). Stage 4: the friction head alone (--friction-epochs, lr
1e-3) on the final network's spectra of every training view, relative error with overestimates
weighted --friction-over (2): an overestimated μ lets a foot slide, an underestimate only
narrows the cone; it seeds its own generators, so --resume-from FILE (a stage-3 file of the
same settings) runs it alone with the result of one run. Adam with cosine decay in every
stage; batch 32.

L_spec = MSE(s, y) + λ·mean((Δs − Δy)²), Δ the difference between neighbouring bands
(--smooth λ): matching the target's band-to-band slope, not just its values. fc2 maps every
band independently, and Adam's per-weight step sizes give each band its own noise, which the
MSE barely sees (a 0.005 jitter costs 2.5e-5 of MSE) but makes every curve jagged; measured
reflectance is smooth at 0.4 nm spacing, so its slope is the right target for the slope.
It does not pull towards a flat curve (a plain penalty on |Δs| would).

Dead bands: the output ReLU of fc2 (the architecture's) closes a band for good when its
pre-activation goes negative for every input — no gradient reaches it again. With PyTorch's
default init, measured on 262 training views of this dataset, 3.7 % of fc2's units (≈ 57
bands) start closed for every view and 20 % for more than 90 % of them (fc1's outputs are
all positive, so a unit whose weights sum negative is negative for nearly every input);
training reopened some, and 44 stayed at 0 in the earlier bundle. fc2 is therefore initialised to output the mean training
spectrum (bias = mean target, weights 0): every band starts open at a positive value, and
the targets (reflectance ≥ 0.02) keep it there.

Scale augmentation: every training patch is seen as --views views: itself and random
crops at scales 0.5–2× (log-uniform; a crop of side S/f of the patch, mirror-extended past
its edges when f < 1, jittered and flipped), resized to the input like any patch
(`rescale_crop`, the same crop `rsnet eval --rescale F` takes, centred). Each epoch takes one
view per patch.

Backbone: a frozen seeded random initialisation (torchvision's init, torch.manual_seed(seed);
no ImageNet weights can be had offline) whose BatchNorm running statistics are estimated once
on 256 training patches. Its output before dense layer 13-N of block 2 (at least dense layer
12's input, 480×28×28) is cached per view, f16, in --workers single-threaded processes; the
last N dense layers (--train-layers, default 0) are frozen in stages 1-2 and trained in stage
3, their BatchNorms keeping the calibrated statistics (eval mode), so training and inference
compute the same function. --reduce1 frozen (the default) also keeps reduce1 at its seeded
init and caches its output: on the project's contended CPU its weight gradient was ~3/4 of a
training step (the model card has the measured times).

Exports the reference state-dict layout (SPEC §1) as safetensors with metadata labels,
trained, source and "ood" (OOD statistics of the x_f texture statistics, see ood_stats), then:
    target/release/rsnet convert OUT.safetensors -o weights/rsnet-default.safetensors --f16

    python python/train.py                    # data/generated -> out/rsnet-trained.safetensors
"""
import argparse
import csv
import json
import os
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from PIL import Image

import rsnet_ref
from rsnet_ref import RSNet, preprocess

N_BANDS = rsnet_ref.N_BANDS
ALPHA = 0.7


# ---------------------------------------------------------------- dataset (shared) --
def load_index(d):
    with open(os.path.join(d, "index.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    spec = np.fromfile(os.path.join(d, "spectra.f32"), dtype="<f4")
    assert spec.size == len(rows) * N_BANDS, "spectra.f32 does not hold %d x %d values" % (len(rows), N_BANDS)
    meta = json.load(open(os.path.join(d, "meta.json")))
    return rows, spec.reshape(len(rows), N_BANDS), meta


def load_images(d, rows, size=224):
    """Preprocessed [N,3,size,size] tensor, exactly the engine's preprocessing."""
    return torch.stack([preprocess(Image.open(os.path.join(d, r["file"])), size) for r in rows])


def load_rgb(d, rows):
    """The patches as uint8 [H,W,3] arrays."""
    return [np.asarray(Image.open(os.path.join(d, r["file"])).convert("RGB")) for r in rows]


def select(rows, splits):
    return [i for i, r in enumerate(rows) if r["split"] in splits]


# ------------------------------------------------------------------ scale views --
SCALE_RANGE = (0.5, 2.0)


def mirror_index(i, n):
    """Index i of a signal of length n mirrored past both ends (edge sample repeated), any i."""
    i = np.mod(i, 2 * n)
    return np.where(i < n, i, 2 * n - 1 - i)


def rescale_crop(img, f, top=None, left=None):
    """The patch `img` [H,W,3] as seen at f× magnification: the crop of side
    floor(H/f + 0.5) × floor(W/f + 0.5) at (top, left) (default: centred, floor division) of
    the patch mirror-extended past its edges, as uint8. The engine then resizes it to the
    input like any patch. Same arithmetic as rsnet::dataset::rescale_crop."""
    h, w = img.shape[:2]
    ch, cw = max(1, int(np.floor(h / f + 0.5))), max(1, int(np.floor(w / f + 0.5)))
    top = (h - ch) // 2 if top is None else top
    left = (w - cw) // 2 if left is None else left
    return img[mirror_index(top + np.arange(ch), h)][:, mirror_index(left + np.arange(cw), w)]


def random_view(rng, img):
    """A training view: scale log-uniform in SCALE_RANGE, centre jittered by up to ±1/4 of the
    patch, flipped half the time."""
    h, w = img.shape[:2]
    f = float(np.exp(rng.uniform(np.log(SCALE_RANGE[0]), np.log(SCALE_RANGE[1]))))
    ch, cw = max(1, int(np.floor(h / f + 0.5))), max(1, int(np.floor(w / f + 0.5)))
    top = (h - ch) // 2 + int(rng.integers(-(h // 4), h // 4 + 1))
    left = (w - cw) // 2 + int(rng.integers(-(w // 4), w // 4 + 1))
    v = rescale_crop(img, f, top, left)
    return v[:, ::-1] if rng.random() < 0.5 else v


def preprocess_array(a, size=224):
    return preprocess(Image.fromarray(np.ascontiguousarray(a), "RGB"), size)


# ------------------------------------------------------------------------- model --
def frozen_features(model, x, first):
    """The frozen part of the backbone: conv0 .. transition1 (x_8), then dense layers
    1 .. first-1 of block 2 -> their concatenated output [B, 128 + 32·(first-1), 28, 28]."""
    b = model.backbone
    x8 = b.transition1(b.denseblock1(b.pool0(b.relu0(b.norm0(b.conv0(x))))))
    feats = [x8]
    for i in range(1, first):
        feats.append(getattr(b.denseblock2, "denselayer%d" % i)(feats))
    return torch.cat(feats, 1)


def block2_tail(model, h, first):
    """x_f = concat(x_8, denseblock2.denselayer12 output) (SPEC §1), [B,160,28,28], from the
    frozen part's output `h` (dense layers first .. 12 run here)."""
    feats, new = [h], h[:, -32:]
    for i in range(first, 13):
        new = getattr(model.backbone.denseblock2, "denselayer%d" % i)(feats)
        feats.append(new)
    return torch.cat([h[:, :128], new], 1)


def backbone_features(model, x):
    return block2_tail(model, frozen_features(model, x, 13), 13)


def top_forward(model, xf):
    return top_from_r1(model, F.relu(model.reduce1(xf)))


def top_from_r1(model, r1):
    """reduce2 .. fc2 from reduce1's (ReLU'd) output."""
    y = F.relu(model.reduce2(r1))
    return F.relu(model.fc2(F.relu(model.fc1(torch.flatten(y, 1)))))


def heads_forward(model, s):
    return model.head_terrain(s), model.head_friction(s).squeeze(-1)


def init_mean_output(layer, mean_spectrum):
    """A ReLU-output linear layer starts by outputting the mean training spectrum (every band
    open, positive): bias = the mean, weights 0. Zero weights also mean that no gradient
    reaches the layers below until this one has learnt something: with random (even scaled
    down) weights, the quickest way to lower the loss around the mean is to silence the
    input (every fc1 unit pushed below 0 by Adam's full-size steps), which killed the whole
    network in a first try (validation MSE stuck at the variance)."""
    with torch.no_grad():
        layer.bias.copy_(mean_spectrum)
        layer.weight.zero_()


def spectral_loss(s, y, smooth):
    """MSE + smooth · mean((Δs − Δy)²) over neighbouring bands (see the module doc)."""
    loss = F.mse_loss(s, y)
    if smooth > 0:
        loss = loss + smooth * F.mse_loss(s[:, 1:] - s[:, :-1], y[:, 1:] - y[:, :-1])
    return loss


def friction_loss(mu, y, kind):
    """L1 ('l1') or relative L1 ('relative': |mu_hat - mu| / mu). The relative form is the
    error a friction-cone controller feels: its cone is mu_hat * f_z, so what makes a foot slip
    is the ratio mu_hat / mu (the quadruped's estimated-mu controller survives about 1.6x
    overestimation at low mu), and a 0.1 error is harmless on asphalt (0.74) but fatal on a
    slick plate (0.10). Plain L1 weighs both the same."""
    if kind == "relative":
        return ((mu - y).abs() / y).mean()
    return F.l1_loss(mu, y)


def friction_stage_loss(mu, y, over):
    """Relative error with overestimates weighted `over`×: an overestimated μ lets the
    controller ask a foot for more tangential force than the ground gives (it slides, the
    robot can fall), an underestimate only narrows the cone (conservative forces; the
    quadruped's oracle walks at μ = 0.05)."""
    r = (mu - y) / y
    return (over * r.clamp(min=0) + (-r).clamp(min=0)).mean()


def roughness(s):
    """Mean |s[b+1] − s[b]| per row."""
    return (s[:, 1:] - s[:, :-1]).abs().mean(1)


def calibrate_bn(model, images, batch=32):
    """Running BN statistics of the (random, frozen) backbone from training images."""
    bb = model.backbone
    for m in bb.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None  # cumulative average
    bb.train()
    with torch.no_grad():
        for i in range(0, len(images), batch):
            backbone_features(model, images[i:i + batch])
    bb.eval()
    for m in bb.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.momentum = 0.1


_WORKER = {}


def _worker_init(state, labels, first, threads):
    torch.set_num_threads(threads)
    m = RSNet(224, terrain_labels=labels, friction=True)
    m.load_state_dict(state)
    _WORKER.update(model=m.eval(), first=first)


def _worker_batch(views):
    with torch.no_grad():
        x = torch.stack([preprocess_array(v) for v in views])
        return frozen_features(_WORKER["model"], x, _WORKER["first"]).half()


def cached_frozen(model, views, first, batch=16, workers=1):
    """The frozen part's output (f16) for every view (uint8 arrays), preprocessed in batches
    of `batch` to bound memory, in `workers` single-threaded processes (the same batches
    whatever their number, so the same values)."""
    from tqdm import tqdm

    chunks = [views[i:i + batch] for i in range(0, len(views), batch)]
    bar = dict(desc="frozen backbone, every view", unit="batch", total=len(chunks))
    if workers <= 1:  # the model itself: building a copy here would draw from torch's RNG
        _WORKER.update(model=model.eval(), first=first)
        return torch.cat([_worker_batch(c) for c in tqdm(chunks, **bar)])
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, _worker_init, (model.state_dict(), model.labels, first, 1)) as pool:
        return torch.cat(list(tqdm(pool.imap(_worker_batch, chunks), **bar)))


def xf_of(model, h, first, batch=64):
    with torch.no_grad():
        return torch.cat([block2_tail(model, h[i:i + batch].float(), first).half() for i in range(0, len(h), batch)])


# --------------------------------------------------------------------------- OOD --
def xf_stats(xf):
    """Texture statistics of x_f [B,160,H,W]: per-channel mean, then population std -> [B,320]
    (what the engine returns with every pass: rsnet::model::config::XF_STATS)."""
    return torch.cat([xf.mean((2, 3)), xf.std((2, 3), unbiased=False)], 1)


OOD_FORMAT = "xf-stats-relative-mahalanobis-v2"


def ood_stats(feats, classes, labels, var_kept=0.99):
    """Relative Mahalanobis statistics (Ren et al. 2021, arXiv 2106.09022) of the training
    split's x_f statistics (src/ood.rs): standardise, project on the first k principal
    components (the smallest k keeping `var_kept` of the variance - fixed in advance, not
    tuned on the held-out classes - and at most (n - C)/2), per-class means, pooled within-class covariance, and the
    training split as one background class. score = min_c d_c - d_0 (squared distances).
    Stored as the JSON metadata value "ood"."""
    f = feats.astype(np.float64)
    mean, scale = f.mean(0), f.std(0) + 1e-6
    x = (f - mean) / scale
    _, sv, vt = np.linalg.svd(x, full_matrices=False)
    ev = np.cumsum(sv ** 2) / np.sum(sv ** 2)
    # at most (n - C) / 2 components, so the within-class covariance stays estimable
    k = max(1, min(int(np.searchsorted(ev, var_kept)) + 1, (len(f) - len(labels)) // 2))
    comp = vt[:k]
    z = x @ comp.T
    cm = np.stack([z[classes == c].mean(0) for c in range(len(labels))])
    resid = z - cm[classes]
    ci = np.linalg.inv(resid.T @ resid / len(z) + 1e-6 * np.eye(k))
    bm = z.mean(0)
    bci = np.linalg.inv(np.cov(z.T) + 1e-6 * np.eye(k))
    st = {
        "format": OOD_FORMAT, "k": k, "var_kept": var_kept, "labels": list(labels),
        "mean": [float("%.9g" % v) for v in mean],
        "scale": [float("%.9g" % v) for v in scale],
        "components": [[float("%.9g" % v) for v in row] for row in comp],
        "class_means": [[float("%.9g" % v) for v in row] for row in cm],
        "cov_inv": [[float("%.9g" % v) for v in row] for row in ci],
        "background_mean": [float("%.9g" % v) for v in bm],
        "background_cov_inv": [[float("%.9g" % v) for v in row] for row in bci],
    }
    score = ood_score(st, f)
    st["train_p95"] = float(np.percentile(score, 95))
    st["train_p99"] = float(np.percentile(score, 99))
    return st


def ood_score(stats, feats):
    """The score of each row of x_f statistics [N,320] (same arithmetic as src/ood.rs)."""
    x = (feats.astype(np.float64) - np.asarray(stats["mean"])) / np.asarray(stats["scale"])
    z = x @ np.asarray(stats["components"]).T
    ci, bci = np.asarray(stats["cov_inv"]), np.asarray(stats["background_cov_inv"])
    d = np.stack([np.einsum("ni,ij,nj->n", z - m, ci, z - m) for m in np.asarray(stats["class_means"])], 1)
    bz = z - np.asarray(stats["background_mean"])
    return d.min(1) - np.einsum("ni,ij,nj->n", bz, bci, bz)


def auroc(neg, pos):
    """P(score_pos > score_neg) (ties count half)."""
    neg, pos = np.asarray(neg), np.asarray(pos)
    allv = np.concatenate([neg, pos])
    order = allv.argsort(kind="mergesort")
    ranks = np.empty(len(allv))
    sv = allv[order]
    i = 0
    while i < len(sv):
        j = i
        while j + 1 < len(sv) and sv[j + 1] == sv[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    rp = ranks[len(neg):].sum()
    return float((rp - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


# ------------------------------------------------------------------------ export --
def save_reference(model, path, meta):
    from safetensors.torch import save_file

    sd = {k: v.detach().float().contiguous() for k, v in model.state_dict().items()
          if not k.endswith("num_batches_tracked") and not any(
              k.startswith("backbone." + p) for p in ("transition2", "transition3", "denseblock3", "denseblock4", "norm5"))}
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    save_file(sd, path, metadata={k: str(v) for k, v in meta.items()})


def round_f16_(model):
    """Rounds every parameter/buffer to float16 and back: what the bundled f16 file holds."""
    with torch.no_grad():
        for t in list(model.parameters()) + list(model.buffers()):
            if t.is_floating_point():
                t.copy_(t.half().float())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data/generated")
    ap.add_argument("--out", default="out/rsnet-trained.safetensors")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pretrain-epochs", type=int, default=15)
    ap.add_argument("--head-epochs", type=int, default=5, help="heads alone on the pretrained spectra, before joint")
    ap.add_argument("--joint-epochs", type=int, default=8)
    ap.add_argument("--joint-lr", type=float, default=2e-4,
                    help="joint stage: at 1e-3 the CE term (~1) swamps the spectral MSE (~0.005) and the spectra degrade")
    ap.add_argument("--joint-spec-weight", type=float, default=300.0, metavar="W",
                    help="joint loss alpha*L_task + (1-alpha)*W*L_spec: W scales L_spec (~0.005) towards L_task (~1)")
    ap.add_argument("--friction-loss", choices=("relative", "l1"), default="relative",
                    help="relative: |mu_hat - mu| / mu (the ratio a friction-cone controller feels); l1: |mu_hat - mu|")
    ap.add_argument("--smooth", type=float, default=100.0, help="λ of the band-slope term of L_spec (0 = plain MSE)")
    ap.add_argument("--views", type=int, default=3, help="views per training patch: itself + random-scale crops")
    ap.add_argument("--train-layers", type=int, default=4, choices=range(0, 13), metavar="N",
                    help="the last N dense layers of block 2 are trained in the joint stage (0: backbone frozen)")
    ap.add_argument("--reduce1", choices=("train", "frozen"), default="train",
                    help="frozen: reduce1 keeps its seeded init and its output is cached (training ~4x cheaper)")
    ap.add_argument("--cache", default="out/backbone-cache.pt", help="frozen-backbone cache file (reused when it matches; '' = none)")
    ap.add_argument("--friction-epochs", type=int, default=30,
                    help="stage 4: the friction head alone on the final spectra (0: none)")
    ap.add_argument("--friction-over", type=float, default=2.0,
                    help="stage 4: weight of overestimates in the relative friction error (underestimates: 1)")
    ap.add_argument("--resume-from", default=None, metavar="FILE",
                    help="a stage-3 file this command wrote (same settings): run only stage 4 and the export")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--workers", type=int, default=2, help="processes caching the frozen backbone's output")
    ap.add_argument("--threads", type=int, default=1,
                    help="1 by default: on a contended CPU two threads ran 4x slower than one (spin-waits)")
    ap.add_argument("--bundle", default=None, metavar="FILE",
                    help="then run `cargo run --release -- convert OUT -o FILE --f16` (e.g. weights/rsnet-default.safetensors)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    from tqdm import tqdm

    t0 = time.time()
    rows, spec, meta = load_index(a.data)
    labels = meta["classes"]
    cidx = {c: i for i, c in enumerate(labels)}
    tr, va = select(rows, ("train",)), select(rows, ("val",))
    print("train %d, val %d, classes %s" % (len(tr), len(va), labels))
    rgb = load_rgb(a.data, rows)
    y_spec = torch.from_numpy(spec)
    y_cls = torch.tensor([cidx.get(r["class"], -1) for r in rows])
    y_mu = torch.tensor([float(r["mu"]) for r in rows])

    # views: per training row `--views` (0 = the patch itself), per validation row the patch
    # (rescaled validation figures: python/evaluate.py --rescale, rsnet eval --rescale)
    view_row, view_of, views = [], {}, []
    for i in tr:
        vr = np.random.default_rng([a.seed, i])
        for k in range(a.views):
            view_of[(i, k)] = len(views)
            views.append(rgb[i] if k == 0 else random_view(vr, rgb[i]))
            view_row.append(i)
    for i in va:
        view_of[(i, "val")] = len(views)
        views.append(rgb[i])
        view_row.append(i)
    view_row = torch.tensor(view_row)

    model = RSNet(224, terrain_labels=labels, friction=True)  # torchvision init under manual_seed
    gen = torch.Generator().manual_seed(a.seed)
    calib_rows = [tr[j] for j in torch.randperm(len(tr), generator=gen)[:256].tolist()]
    first = 13 - a.train_layers  # first trained dense layer of block 2 (13: none)
    cache_first = min(first, 12)  # the cache holds dense layer 12's input at least: shared by N = 0 and 1

    import hashlib

    img_hash = hashlib.sha256(b"".join(open(os.path.join(a.data, rows[i]["file"]), "rb").read()
                                       for i in range(0, len(rows), 97))).hexdigest()
    key = {"n": len(rows), "seed": a.seed, "files": rows[0]["file"] + rows[-1]["file"], "spec": float(spec.sum()),
           "images": img_hash, "textures": meta.get("texture_mode"), "views": a.views, "first": cache_first,
           "view_sum": int(sum(int(v.sum()) for v in views[::53])), "torch": str(torch.__version__), "f16": True}
    hf = None
    if a.cache and os.path.exists(a.cache):
        c = torch.load(a.cache, weights_only=False)  # our own cache file
        if c.get("key") == key:
            hf = c["h"]
            model.backbone.load_state_dict(c["backbone"])  # calibrated and rounded, as below
            print("calibrated backbone and its frozen part's output from cache %s" % a.cache)
    if hf is None:
        calibrate_bn(model, torch.stack([preprocess_array(rgb[i]) for i in calib_rows]))
        round_f16_(model.backbone)
        model.backbone.eval()
        hf = cached_frozen(model, views, cache_first, workers=a.workers)
        if a.cache:
            os.makedirs(os.path.dirname(a.cache) or ".", exist_ok=True)
            torch.save({"key": key, "h": hf, "backbone": model.backbone.state_dict()}, a.cache)
    del views
    print("frozen backbone output %s ready after %.0f s" % (tuple(hf.shape), time.time() - t0))
    round_f16_(model)  # the bundled file is f16: train on what the engine will compute
    init_mean_output(model.fc2, y_spec[tr].mean(0))
    for p in model.backbone.parameters():
        p.requires_grad_(False)
    model.backbone.eval()  # BatchNorms keep their calibrated statistics throughout
    if a.resume_from:  # stages 1-3 were run by an earlier train.py run that wrote this file
        from safetensors.torch import load_file

        missing, unexpected = model.load_state_dict(load_file(a.resume_from), strict=False)
        assert not unexpected and all(k.endswith("num_batches_tracked") or ".transition" in k or "denseblock3" in k
                                      or "denseblock4" in k or "norm5" in k for k in missing), (missing, unexpected)
    xf = None if a.resume_from else xf_of(model, hf, cache_first)  # x_f, trained layers still frozen: stages 1-2
    print("x_f ready after %.0f s" % (time.time() - t0))
    state = {"tail_trained": bool(a.resume_from)}
    r1 = None
    if a.reduce1 == "frozen" and not a.resume_from:  # its (ReLU'd) output once per view: training is then GEMMs only
        for p in model.reduce1.parameters():
            p.requires_grad_(False)
        with torch.no_grad():
            r1 = torch.cat([F.relu(model.reduce1(xf[j:j + 64].float())).half() for j in range(0, len(xf), 64)])
        print("reduce1 output ready after %.0f s" % (time.time() - t0))

    def spectra_of(vidx):
        if state["tail_trained"]:
            return top_forward(model, block2_tail(model, hf[vidx].float(), cache_first))
        if r1 is not None:
            return top_from_r1(model, r1[vidx].float())
        return top_forward(model, xf[vidx].float())

    def evaluate():
        model.eval()
        with torch.no_grad():
            mse, acc, mae, rough, s_max = [], [], [], [], []
            for j in range(0, len(va), 64):
                rws = va[j:j + 64]
                vidx = torch.tensor([view_of[(i, "val")] for i in rws])
                b = torch.tensor(rws)
                s = spectra_of(vidx)
                lg, mu = heads_forward(model, s)
                mse.append(((s - y_spec[b]) ** 2).mean(1))
                acc.append((lg.argmax(1) == y_cls[b]).float())
                mae.append((mu - y_mu[b]).abs())
                rough.append(roughness(s))
                s_max.append(s.max(0).values)
        dead = int((torch.stack(s_max).max(0).values <= 0).sum())  # bands 0 for every patch
        acc, mae, vc = torch.cat(acc), torch.cat(mae), y_cls[torch.tensor(va)]
        return {"mse": torch.cat(mse).mean().item(), "acc": acc.mean().item(),
                "mu_mae": mae.mean().item(), "roughness": torch.cat(rough).mean().item(), "dead_bands": dead,
                "class_acc": {c: round(acc[vc == k].mean().item(), 4) for k, c in enumerate(labels)},
                "class_mu_mae": {c: round(mae[vc == k].mean().item(), 4) for k, c in enumerate(labels)}}

    log = []
    train_views = torch.tensor([[view_of[(i, k)] for k in range(a.views)] for i in tr])

    def run_stage(name, epochs, joint, lr, heads_only=False, train_tail=False):
        if epochs <= 0:
            return
        if train_tail and first < 13:
            for i in range(first, 13):
                for p in getattr(model.backbone.denseblock2, "denselayer%d" % i).parameters():
                    p.requires_grad_(True)
            state["tail_trained"] = True
        ps = [p for n, p in model.named_parameters() if p.requires_grad and (not heads_only or n.startswith("head_"))]
        opt = torch.optim.Adam(ps, lr=lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
        bar = tqdm(range(epochs), desc=name, unit="epoch")
        for ep in bar:
            model.train()
            model.backbone.eval()
            perm = torch.randperm(len(tr), generator=gen)
            pick = torch.randint(0, a.views, (len(tr),), generator=gen)
            tot, t_ep = 0.0, time.time()
            for j in range(0, len(perm), a.batch):
                pj = perm[j:j + a.batch]
                vidx = train_views[pj, pick[pj]]
                b = view_row[vidx]
                if heads_only:
                    with torch.no_grad():
                        s = spectra_of(vidx)
                else:
                    s = spectra_of(vidx)
                l_spec = spectral_loss(s, y_spec[b], a.smooth)
                if joint:
                    lg, mu = heads_forward(model, s)
                    l_task = F.cross_entropy(lg, y_cls[b]) + friction_loss(mu, y_mu[b], a.friction_loss)
                    loss = l_task if heads_only else ALPHA * l_task + (1 - ALPHA) * a.joint_spec_weight * l_spec
                else:
                    loss = l_spec
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(b)
            sched.step()
            ev = evaluate()
            log.append({"stage": name, "epoch": ep, "train_loss": tot / len(tr), "epoch_s": round(time.time() - t_ep, 1),
                        **{"val_" + k: v for k, v in ev.items()}})
            bar.set_postfix(loss="%.4g" % (tot / len(tr)), mse="%.4g" % ev["mse"], acc="%.3f" % ev["acc"],
                            mae="%.3f" % ev["mu_mae"], rough="%.2g" % ev["roughness"], dead=ev["dead_bands"])

    if not a.resume_from:
        run_stage("pretrain", a.pretrain_epochs, joint=False, lr=a.lr)
        run_stage("heads", a.head_epochs, joint=True, lr=a.lr, heads_only=True)
        run_stage("joint", a.joint_epochs, joint=True, lr=a.joint_lr, train_tail=True)
    model.eval()
    round_f16_(model)  # what is bundled is f16

    # Stage 4: the friction head alone on the (frozen, rounded) network's spectra of every
    # training view, relative error with overestimates weighted --friction-over×. Its own
    # seeds, so running it on a saved stage-3 file (--resume-from) gives what one run gives.
    if a.friction_epochs > 0:
        torch.manual_seed(a.seed + 1)  # the head's dropout
        g4 = torch.Generator().manual_seed(a.seed + 1)
        with torch.no_grad():
            allv = train_views.flatten()
            s_tr = torch.cat([spectra_of(allv[j:j + 64]) for j in range(0, len(allv), 64)]).view(len(tr), a.views, -1)
            vv = torch.tensor([view_of[(i, "val")] for i in va])
            s_va = torch.cat([spectra_of(vv[j:j + 64]) for j in range(0, len(vv), 64)])
        print("stage 4 spectra ready after %.0f s" % (time.time() - t0))
        head = model.head_friction
        opt = torch.optim.Adam(head.parameters(), lr=a.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, a.friction_epochs)
        y_tr, y_va, c_va = y_mu[torch.tensor(tr)], y_mu[torch.tensor(va)], y_cls[torch.tensor(va)]
        for ep in tqdm(range(a.friction_epochs), desc="friction head", unit="epoch"):
            head.train()
            perm = torch.randperm(len(tr), generator=g4)
            pick = torch.randint(0, a.views, (len(tr),), generator=g4)
            tot = 0.0
            for j in range(0, len(perm), a.batch):
                pj = perm[j:j + a.batch]
                loss = friction_stage_loss(head(s_tr[pj, pick[pj]]).squeeze(-1), y_tr[pj], a.friction_over)
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(pj)
            sched.step()
            head.eval()
            with torch.no_grad():
                mu = head(s_va).squeeze(-1)
            ratio = mu / y_va
            log.append({"stage": "friction", "epoch": ep, "train_loss": tot / len(tr),
                        "val_mu_mae": (mu - y_va).abs().mean().item(),
                        "val_class_mu_mae": {c: round((mu - y_va).abs()[c_va == k].mean().item(), 4)
                                             for k, c in enumerate(labels)},
                        "val_class_ratio_le_1_6": {c: round((ratio[c_va == k] <= 1.6).float().mean().item(), 4)
                                                   for k, c in enumerate(labels)}})
        model.eval()
        round_f16_(model)
    minutes = (time.time() - t0) / 60

    # the OOD statistics of the training split's x_f (the patch itself, view 0) and the final
    # validation figures come from the rounded model
    with torch.no_grad():
        v0 = train_views[:, 0]
        feats = torch.cat([xf_stats(block2_tail(model, hf[v0[j:j + 64]].float(), cache_first))
                           for j in range(0, len(v0), 64)]).numpy()
    stats = ood_stats(feats, np.array([cidx[rows[i]["class"]] for i in tr]), labels)
    print("OOD statistics: k = %d, training p99 %.2f" % (stats["k"], stats["train_p99"]))
    state["tail_trained"] = True  # x_f through the (rounded) dense layer(s) after the cache
    ev = evaluate()
    t_rough = roughness(y_spec[va]).mean().item()
    summary = {"val_mse": ev["mse"], "val_acc": ev["acc"], "val_mu_mae": ev["mu_mae"],
               "val_roughness": ev["roughness"], "val_target_roughness": t_rough,
               "val_dead_bands": ev["dead_bands"], "train_minutes": round(minutes, 1)}
    print(json.dumps(summary))
    settings = {"seed": a.seed, "pretrain_epochs": a.pretrain_epochs, "head_epochs": a.head_epochs,
                "joint_epochs": a.joint_epochs, "batch": a.batch, "lr": a.lr, "joint_lr": a.joint_lr,
                "optimizer": "Adam + cosine decay", "alpha": ALPHA,
                "joint_spec_weight": a.joint_spec_weight, "friction_loss": a.friction_loss,
                "friction_epochs": a.friction_epochs, "friction_over": a.friction_over, "smooth": a.smooth, "views": a.views,
                "scale_range": list(SCALE_RANGE), "fc2_init": "bias = mean training spectrum, weights 0",
                "train_layers": a.train_layers, "reduce1": a.reduce1,
                "backbone": ("frozen seeded random init (torchvision init, torch.manual_seed(%d)), BN statistics from "
                             "256 training patches; %s") % (
                    a.seed, "the last %d dense layer(s) of block 2 trained in the joint stage (BN statistics kept)"
                    % a.train_layers if a.train_layers else "nothing of it trained")}
    meta_out = {
        "labels": json.dumps(labels), "trained": "true",
        "source": "python/train.py on the earthlib/colour-science stand-in dataset (seed %d; %s)" % (a.seed, settings["backbone"]),
        "training": json.dumps(settings), "metrics": json.dumps(summary),
        "ood": json.dumps(stats, separators=(",", ":")),
    }
    save_reference(model.cpu(), a.out, meta_out)
    with open(os.path.splitext(a.out)[0] + ".log.json", "w") as f:
        json.dump({"settings": settings, "summary": summary, "epochs": log}, f, indent=1)
    print("wrote %s (%.1f min)" % (a.out, minutes))
    if a.bundle:
        import subprocess

        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        subprocess.run(["cargo", "run", "--release", "--quiet", "--", "convert", os.path.abspath(a.out),
                        "-o", os.path.abspath(a.bundle), "--f16"], cwd=root, check=True)


if __name__ == "__main__":
    main()
