"""Train RS-Net end to end on the stand-in dataset (SPEC.md §1 training, paper §III-B).

Every layer trains, stem to heads, from torchvision's initialisation under the seed (no
ImageNet weights can be had offline), at the input side the data has (--side, default 64:
the patches are rendered at 64 px, so a 224² input only upsamples them 3.5× — 12× the
arithmetic for no information; the model card has the side-vs-accuracy-vs-speed table):

  stage 1, spectral pretraining: L_spec, --pretrain-epochs (paper: pretrain on L_spec);
  stage 2, joint: L = α·L_task + (1-α)·W·L_spec, α = 0.7 (the paper's), --joint-epochs,
           L_task = cross-entropy (terrain head) + L1 |μ̂ − μ| (friction head, the paper's);
  stage 3, friction head alone (--friction-epochs, L1, everything else frozen in eval mode):
           after stage 2 the terrain head told slick_plate from the rest on 74 % of
           validation plates but the friction head, sharing the same spectra, still gave
           them μ̂ 0.06–0.66 (median 0.40, μ = 0.10): one L1 term among CE and W·L_spec
           had not fitted it.
Adam, cosine decay in each stage after a linear warm-up, batch 32. W = --joint-spec-weight scales L_spec (≈ 0.004)
to the task term's size (≈ 1), so the joint stage does not rewrite the spectra for the
classifier (measured in the earlier bundle: validation MSE 0.0045 → 0.0072 with W = 1).

L_spec = MSE(s, y) + λ·mean((Δs − Δy)²), Δ the difference between neighbouring bands
(--smooth λ): the target's band-to-band slope, not just its values (fc2 maps every band
independently and Adam gives each band its own step noise, which the MSE barely sees).
fc2 starts at the mean training spectrum (bias = mean target, weights 0): with PyTorch's
default init ≈ 3.7 % of fc2's units start closed for every input behind the output ReLU and
no gradient ever reopens them (dead bands).

Why the bottleneck's ReLUs leak at first (--leak 0.1, falling linearly to 0 over --leak-frac
of the epochs; the rest, and every exported figure, is the engine's plain ReLU): from random
initialisation the features carry nothing about the targets yet, and the quickest way down
from the mean output is to silence them. Measured (64², batch 32, Adam 1e-3): reduce2's 9
channels — the 144 units everything passes through — were closed for every input after 2
steps and never reopened (validation MSE stuck at the targets' variance, 0.0147, accuracy
1/6), whatever fc2's init, L_spec's weight (1–300) or a 100-step warm-up. With a 0.1 leak the
gradient still reaches a closed unit and the network learns (MSE 0.0061 after 4 epochs of
L_spec). A fresh Adam at the joint stage's start does the same damage to a trained network
(MSE 0.0061 → 0.0148 in one epoch at 1e-3), hence --warmup-steps per stage and --joint-lr 3e-4.

Views (translation, seams and scale): every step draws a fresh view of each patch — a crop
of side 64/f (f log-uniform in 0.5–2×, with probability --scale-prob, else 1) at a uniformly
random offset of the patch extended past its edges either periodically (the texture tiled, as
a region filled with one material shows it: crops across the seams) or mirrored, then flipped
and transposed at random, resized to the side like any patch. A 64-px crop anywhere inside a
region of one material is such a view. `rescale_crop` is the centred crop `rsnet eval
--rescale F` takes.

Conservative friction μ_lo (a split-conformal lower bound): --calib-frac of the training
split's source spectra (per class, seeded) are held out of training; the residuals μ̂ − μ on
--calib-views random views of each of their patches give, per predicted class, the margin
m_k = the ⌈(n+1)·q⌉-th smallest residual (q = --mu-lo-coverage, 0.9), so that μ ≥ μ̂ − m_k
on a fraction q of such patches (clamped: m_k ≥ 0). The engine reports μ_lo = max(0, μ̂ − m_k)
beside μ̂ (metadata "friction_lower"); its coverage on validation is in the metrics.

OOD statistics (metadata "ood"): relative Mahalanobis on x_f's texture statistics of the
training patches (the patch itself and one random view each), see ood_stats.

Exports the reference state-dict layout (SPEC §1) as safetensors with metadata labels,
trained, source, training, metrics, ood, friction_lower, input_size; then
    target/release/rsnet convert OUT.safetensors -o weights/rsnet-default.safetensors --f16
(or --bundle FILE does it).

    python python/train.py                    # data/generated -> out/rsnet-trained.safetensors
"""
import argparse
import csv
import json
import os
import time

import numpy as np
import torch
import torch.nn as nn  # noqa: F401  (kept for scripts importing it from here)
import torch.nn.functional as F
from PIL import Image

import rsnet_ref
from rsnet_ref import RSNet, preprocess

N_BANDS = rsnet_ref.N_BANDS
ALPHA = 0.7
PATCH = 64  # the rendered patches' side (data/README.md)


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


# ------------------------------------------------------------------------- views --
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


def random_view(rng, img, scale_prob=0.5):
    """A training view (see the module doc): scale f log-uniform in SCALE_RANGE with
    probability `scale_prob` (else 1), a uniformly random offset into the patch extended
    periodically (tiled: crops across the seams) or mirrored, random flips and transpose."""
    h, w = img.shape[:2]
    f = 1.0
    if rng.random() < scale_prob:
        f = float(np.exp(rng.uniform(np.log(SCALE_RANGE[0]), np.log(SCALE_RANGE[1]))))
    ch, cw = max(1, int(np.floor(h / f + 0.5))), max(1, int(np.floor(w / f + 0.5)))
    top, left = int(rng.integers(0, h)), int(rng.integers(0, w))
    ext = (lambda i, n: np.mod(i, n)) if rng.random() < 0.5 else mirror_index
    v = img[ext(top + np.arange(ch), h)][:, ext(left + np.arange(cw), w)]
    if rng.random() < 0.5:
        v = v[:, ::-1]
    if rng.random() < 0.5:
        v = v[::-1]
    if ch == cw and rng.random() < 0.5:
        v = v.transpose(1, 0, 2)
    return v


def preprocess_array(a, size=224):
    return preprocess(Image.fromarray(np.ascontiguousarray(a), "RGB"), size)


def view_batch(seed, epoch, rows, rgb, side, scale_prob):
    """Fresh views of the patches `rows` for one step: seeded by (seed, epoch, row), so a
    run is reproducible whatever the batch order."""
    return torch.stack([preprocess_array(random_view(np.random.default_rng([seed, epoch, i]), rgb[i], scale_prob), side)
                        for i in rows])


# ------------------------------------------------------------------------- model --
def init_mean_output(layer, mean_spectrum):
    """A ReLU-output linear layer starts by outputting the mean training spectrum (every band
    open, positive): bias = the mean, weights 0. Zero weights also mean that no gradient
    reaches the layers below until this one has learnt something: with random (even scaled
    down) weights, the quickest way to lower the loss around the mean is to silence the
    input (every fc1 unit pushed below 0 by Adam's full-size steps), which killed the whole
    network in an earlier try (validation MSE stuck at the variance)."""
    with torch.no_grad():
        layer.bias.copy_(mean_spectrum)
        layer.weight.zero_()


def spectral_loss(s, y, smooth):
    """MSE + smooth · mean((Δs − Δy)²) over neighbouring bands (see the module doc)."""
    loss = F.mse_loss(s, y)
    if smooth > 0:
        loss = loss + smooth * F.mse_loss(s[:, 1:] - s[:, :-1], y[:, 1:] - y[:, :-1])
    return loss


def roughness(s):
    """Mean |s[b+1] − s[b]| per row."""
    return (s[:, 1:] - s[:, :-1]).abs().mean(1)


def run_model(model, x, batch=64):
    """Spectra, terrain logits, μ̂ and x_f statistics of a preprocessed batch (eval mode)."""
    out = {"spectrum": [], "terrain_logits": [], "friction": [], "xf_stats": []}
    with torch.no_grad():
        for i in range(0, len(x), batch):
            o = model.forward_all(x[i:i + batch])
            out["xf_stats"].append(xf_stats(o["xf"]))
            for k in ("spectrum", "terrain_logits", "friction"):
                out[k].append(o[k])
    return {k: torch.cat(v) for k, v in out.items()}


def conformal_margins(residual, pred, k, coverage):
    """Per predicted class, the margin m with μ ≥ μ̂ − m on a fraction `coverage` of the
    calibration views (split conformal: the ⌈(n+1)·q⌉-th smallest residual μ̂ − μ), ≥ 0; a
    class predicted on fewer than 20 views takes the margin over all views."""
    def margin(r):
        r = np.sort(np.asarray(r, dtype=np.float64))
        j = min(len(r) - 1, int(np.ceil((len(r) + 1) * coverage)) - 1)
        return max(0.0, float(r[j]))

    glob = margin(residual)
    per = [margin(residual[pred == c]) if (pred == c).sum() >= 20 else glob for c in range(k)]
    return glob, per


def round_f16_(model):
    """Rounds every parameter/buffer to float16 and back: what the bundled f16 file holds."""
    with torch.no_grad():
        for t in list(model.parameters()) + list(model.buffers()):
            if t.is_floating_point():
                t.copy_(t.half().float())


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


# -------------------------------------------------------------------------- main --
def calib_rows(rows, tr, frac, seed):
    """The training rows whose source spectrum is held out for the μ_lo calibration: per
    class, a seeded `frac` of the class's training spectra (at least one)."""
    if frac <= 0:
        return []
    rng = np.random.default_rng([seed, 77])
    out = []
    for c in sorted({rows[i]["class"] for i in tr}):
        specs = sorted({rows[i]["spectrum"] for i in tr if rows[i]["class"] == c})
        pick = set(rng.choice(specs, max(1, int(round(frac * len(specs)))), replace=False).tolist())
        out += [i for i in tr if rows[i]["class"] == c and rows[i]["spectrum"] in pick]
    return sorted(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data/generated")
    ap.add_argument("--out", default="out/rsnet-trained.safetensors")
    ap.add_argument("--side", type=int, default=64, help="the network's input side (fc1's width follows)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pretrain-epochs", type=int, default=10)
    ap.add_argument("--joint-epochs", type=int, default=40)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--joint-lr", type=float, default=3e-4)
    ap.add_argument("--joint-spec-weight", type=float, default=300.0, metavar="W",
                    help="joint loss alpha*L_task + (1-alpha)*W*L_spec: W scales L_spec (~0.004) towards L_task (~1)")
    ap.add_argument("--smooth", type=float, default=100.0, help="λ of the band-slope term of L_spec (0 = plain MSE)")
    ap.add_argument("--scale-prob", type=float, default=0.5, help="fraction of views drawn at a scale other than 1")
    ap.add_argument("--calib-frac", type=float, default=0.1,
                    help="training spectra held out (per class) to calibrate mu_lo")
    ap.add_argument("--calib-views", type=int, default=8, help="random views per calibration patch")
    ap.add_argument("--mu-lo-coverage", type=float, default=0.9)
    ap.add_argument("--fc2-init", choices=("zero", "default"), default="zero",
                    help="fc2's weights at the start: zero (bias = mean spectrum) or torch's default (bias = mean)")
    ap.add_argument("--leak", type=float, default=0.1,
                    help="negative slope of the bottleneck ReLUs at the start of training, annealed to 0 (see the module doc)")
    ap.add_argument("--leak-frac", type=float, default=0.5,
                    help="fraction of all epochs over which --leak falls linearly to 0 (pure ReLU after)")
    ap.add_argument("--warmup-steps", type=int, default=100, help="linear learning-rate warm-up at the start of each stage (a fresh Adam's first full-size steps "
                         "otherwise close the bottleneck's ReLUs)")
    ap.add_argument("--friction-epochs", type=int, default=20,
                    help="stage 3: the friction head alone on the trained network's spectra (see the module doc)")
    ap.add_argument("--friction-lr", type=float, default=1e-3)
    ap.add_argument("--resume", default=None, metavar="FILE",
                    help="start from a run's exported weights (e.g. with --pretrain-epochs 0 --joint-epochs 0: stage 3 only)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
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
    tr_all, va, ho = select(rows, ("train",)), select(rows, ("val",)), select(rows, ("heldout",))
    cal = calib_rows(rows, tr_all, a.calib_frac, a.seed)
    cal_set = set(cal)
    tr = [i for i in tr_all if i not in cal_set]
    print("train %d (+%d held out for mu_lo), val %d, held-out classes %d, classes %s, side %d"
          % (len(tr), len(cal), len(va), len(ho), labels, a.side))
    rgb = load_rgb(a.data, rows)
    y_spec = torch.from_numpy(spec)
    y_cls = torch.tensor([cidx.get(r["class"], -1) for r in rows])
    y_mu = torch.tensor([float(r["mu"]) for r in rows])
    x_va = torch.stack([preprocess_array(rgb[i], a.side) for i in va])

    model = RSNet(a.side, terrain_labels=labels, friction=True)  # torchvision init under manual_seed
    if a.fc2_init == "zero":
        init_mean_output(model.fc2, y_spec[tr].mean(0))
    else:
        with torch.no_grad():
            model.fc2.bias.copy_(y_spec[tr].mean(0))
    if a.resume:
        from safetensors.torch import load_file

        sd = {k: v.float() for k, v in load_file(a.resume).items()}
        missing, unexpected = model.load_state_dict(sd, strict=False)
        later = ("backbone.transition2", "backbone.transition3", "backbone.denseblock3", "backbone.denseblock4",
                 "backbone.norm5")
        bad = [k for k in missing if not k.endswith("num_batches_tracked") and not k.startswith(later)]
        if bad or unexpected:
            raise SystemExit("train.py: --resume %s: missing %s, unexpected %s" % (a.resume, bad[:5], unexpected[:5]))
        print("resumed from", a.resume)
    gen = torch.Generator().manual_seed(a.seed)

    def evaluate():
        model.eval()
        o = run_model(model, x_va)
        s, b = o["spectrum"], torch.tensor(va)
        acc = (o["terrain_logits"].argmax(1) == y_cls[b]).float()
        mae = (o["friction"] - y_mu[b]).abs()
        vc = y_cls[b]
        return {"mse": ((s - y_spec[b]) ** 2).mean().item(), "acc": acc.mean().item(),
                "mu_mae": mae.mean().item(), "roughness": roughness(s).mean().item(),
                "dead_bands": int((s.max(0).values <= 0).sum()),
                "class_acc": {c: round(acc[vc == k].mean().item(), 4) for k, c in enumerate(labels)},
                "class_mu_mean": {c: round(o["friction"][vc == k].mean().item(), 4) for k, c in enumerate(labels)}}

    log = []
    epoch_counter = [0]

    total_epochs = max(1, a.pretrain_epochs + a.joint_epochs)
    leak_epochs = a.leak_frac * total_epochs
    step_counter = [0]

    def run_stage(name, epochs, joint, lr):
        if epochs <= 0:
            return
        opt = torch.optim.Adam(model.parameters(), lr=lr)
        step_counter[0] = 0  # each stage warms its fresh optimiser up
        bar = tqdm(range(epochs), desc=name, unit="epoch")
        for ep in bar:
            model.train()
            ep_id = epoch_counter[0]
            epoch_counter[0] += 1
            # the bottleneck's leak, falling linearly to 0 by leak_epochs (then the exported ReLU)
            model.leak = a.leak * max(0.0, 1.0 - ep_id / leak_epochs) if leak_epochs > 0 else 0.0
            perm = torch.randperm(len(tr), generator=gen)
            tot, t_ep = 0.0, time.time()
            for j in range(0, len(perm), a.batch):
                b = torch.tensor([tr[k] for k in perm[j:j + a.batch].tolist()])
                if len(b) < 2:  # BatchNorm needs two samples
                    continue
                x = view_batch(a.seed, ep_id, b.tolist(), rgb, a.side, a.scale_prob)
                o = model.forward_all(x)
                l_spec = spectral_loss(o["spectrum"], y_spec[b], a.smooth)
                if joint:
                    l_task = F.cross_entropy(o["terrain_logits"], y_cls[b]) + F.l1_loss(o["friction"], y_mu[b])
                    loss = ALPHA * l_task + (1 - ALPHA) * a.joint_spec_weight * l_spec
                else:
                    loss = l_spec
                warm = min(1.0, (step_counter[0] + 1) / a.warmup_steps) if a.warmup_steps > 0 else 1.0
                for g in opt.param_groups:  # warm-up on top of the cosine schedule
                    g["lr"] = lr * 0.5 * (1 + np.cos(np.pi * ep / epochs)) * warm  # cosine decay per epoch
                step_counter[0] += 1
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(b)
            leak_now = model.leak
            model.leak = 0.0  # validation (and everything after training) runs the exported ReLU
            ev = evaluate()
            log.append({"stage": name, "epoch": ep, "leak": round(leak_now, 4), "train_loss": tot / len(tr),
                        "epoch_s": round(time.time() - t_ep, 1),
                        "elapsed_min": round((time.time() - t0) / 60, 2), **{"val_" + k: v for k, v in ev.items()}})
            bar.set_postfix(loss="%.4g" % (tot / len(tr)), mse="%.4g" % ev["mse"], acc="%.3f" % ev["acc"],
                            mae="%.3f" % ev["mu_mae"], dead=ev["dead_bands"])
            with open(os.path.splitext(a.out)[0] + ".progress.json", "w") as f:
                json.dump(log, f, indent=1)

    def run_friction_stage(epochs, lr):
        """Stage 3: the friction head alone, everything else frozen and in eval mode (what
        inference computes), on fresh views' spectra. Epoch ids continue the run's (new views)."""
        if epochs <= 0:
            return
        model.eval()
        head = model.head_friction
        opt = torch.optim.Adam(head.parameters(), lr=lr)
        bar = tqdm(range(epochs), desc="friction", unit="epoch")
        for ep in bar:
            ep_id = epoch_counter[0] + 1000  # never the views of stages 1-2, even after --resume
            epoch_counter[0] += 1
            perm = torch.randperm(len(tr), generator=gen)
            tot, t_ep = 0.0, time.time()
            for g in opt.param_groups:
                g["lr"] = lr * 0.5 * (1 + np.cos(np.pi * ep / epochs))
            for j in range(0, len(perm), a.batch):
                b = torch.tensor([tr[k] for k in perm[j:j + a.batch].tolist()])
                with torch.no_grad():
                    s = model.forward_all(view_batch(a.seed, ep_id, b.tolist(), rgb, a.side, a.scale_prob))["spectrum"]
                loss = F.l1_loss(head(s).squeeze(-1), y_mu[b])
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(b)
            ev = evaluate()
            log.append({"stage": "friction", "epoch": ep, "leak": 0.0, "train_loss": tot / len(tr),
                        "epoch_s": round(time.time() - t_ep, 1), "elapsed_min": round((time.time() - t0) / 60, 2),
                        **{"val_" + k: v for k, v in ev.items()}})
            bar.set_postfix(loss="%.4g" % (tot / len(tr)), acc="%.3f" % ev["acc"], mae="%.3f" % ev["mu_mae"])
            with open(os.path.splitext(a.out)[0] + ".progress.json", "w") as f:
                json.dump(log, f, indent=1)

    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    resumed = None
    if a.resume and os.path.exists(os.path.splitext(a.resume)[0] + ".log.json"):
        resumed = json.load(open(os.path.splitext(a.resume)[0] + ".log.json"))
        log.extend(resumed["epochs"])  # the whole curve
        epoch_counter[0] = len(log)
    run_stage("pretrain", a.pretrain_epochs, joint=False, lr=a.lr)
    run_stage("joint", a.joint_epochs, joint=True, lr=a.joint_lr)
    run_friction_stage(a.friction_epochs, a.friction_lr)
    model.leak = 0.0
    model.eval()
    round_f16_(model)  # what is bundled is f16: every figure below is the rounded model's
    minutes = (time.time() - t0) / 60

    # μ_lo: split-conformal margins from the held-out calibration rows' random views
    if cal:
        cal_rows = [i for i in cal for _ in range(a.calib_views)]
        xc = torch.stack([preprocess_array(random_view(np.random.default_rng([a.seed, 99, i, k]), rgb[i], a.scale_prob),
                                           a.side) for k, i in enumerate(cal_rows)])
        oc = run_model(model, xc)
        resid = (oc["friction"] - y_mu[torch.tensor(cal_rows)]).numpy()
        m_glob, m_cls = conformal_margins(resid, oc["terrain_logits"].argmax(1).numpy(), len(labels), a.mu_lo_coverage)
    else:
        m_glob, m_cls = 0.0, [0.0] * len(labels)
    lower = {"format": "conformal-margin-v1", "coverage": a.mu_lo_coverage, "margin": round(m_glob, 6),
             "class_margins": [round(m, 6) for m in m_cls],
             "calibration": "%d training rows (%d%% of each class's spectra, never trained on) x %d random views"
                            % (len(cal), round(100 * a.calib_frac), a.calib_views)}
    print("mu_lo margins: global %.4f, per predicted class %s" % (m_glob, [round(m, 3) for m in m_cls]))

    # OOD statistics of the training patches' x_f (the patch itself and one random view each)
    x_fit = torch.stack([preprocess_array(rgb[i] if k == 0 else random_view(np.random.default_rng([a.seed, 55, i]), rgb[i], 0.0),
                                          a.side) for i in tr for k in range(2)])
    feats = run_model(model, x_fit)["xf_stats"].numpy()
    stats = ood_stats(feats, np.array([cidx[rows[i]["class"]] for i in tr for _ in range(2)]), labels)
    print("OOD statistics: k = %d, training p99 %.2f" % (stats["k"], stats["train_p99"]))

    # final validation figures (rounded model): accuracy, MSE, μ̂ per class, μ_lo coverage, OOD AUROC
    ev = evaluate()
    ov = run_model(model, x_va)
    oh = run_model(model, torch.stack([preprocess_array(rgb[i], a.side) for i in ho])) if ho else None
    pred = ov["terrain_logits"].argmax(1).numpy()
    mu_hat = ov["friction"].numpy()
    mu_lo = np.maximum(0.0, mu_hat - np.asarray(m_cls)[pred])
    mu_t = y_mu[torch.tensor(va)].numpy()
    auc = None
    if oh is not None:
        auc = auroc(ood_score(stats, ov["xf_stats"].numpy()), ood_score(stats, oh["xf_stats"].numpy()))
    t_rough = roughness(y_spec[va]).mean().item()
    summary = {"val_mse": ev["mse"], "val_acc": ev["acc"], "val_mu_mae": ev["mu_mae"],
               "val_class_acc": ev["class_acc"], "val_class_mu_mean": ev["class_mu_mean"],
               "val_mu_lo_coverage": float((mu_t >= mu_lo - 1e-6).mean()),
               "val_ood_auroc": auc, "val_roughness": ev["roughness"], "val_target_roughness": t_rough,
               "val_dead_bands": ev["dead_bands"], "train_minutes": round(minutes, 1), "side": a.side}
    print(json.dumps(summary))
    settings = {"seed": a.seed, "side": a.side, "pretrain_epochs": a.pretrain_epochs, "joint_epochs": a.joint_epochs,
                "friction_epochs": a.friction_epochs, "friction_lr": a.friction_lr, "resumed_from": a.resume,
                "batch": a.batch, "lr": a.lr, "joint_lr": a.joint_lr, "optimizer": "Adam + cosine decay per stage",
                "alpha": ALPHA, "joint_spec_weight": a.joint_spec_weight, "friction_loss": "l1", "smooth": a.smooth,
                "views": "fresh random view per patch per step (offset anywhere, wrapped or mirrored; flips, transpose; "
                         "scale 0.5-2x log-uniform with p=%g)" % a.scale_prob,
                "scale_range": list(SCALE_RANGE), "leak": a.leak, "leak_frac": a.leak_frac,
                "warmup_steps": a.warmup_steps, "fc2_init": "bias = mean training spectrum, weights " + ("0" if a.fc2_init == "zero" else "torch's default"),
                "backbone": "trained end to end from torchvision's init under torch.manual_seed(%d)" % a.seed,
                "threads": a.threads}
    if resumed is not None:  # what the resumed run did (stages 1-2), and its wall time
        settings["resumed_settings"] = resumed["settings"]
        settings["resumed_train_minutes"] = resumed["summary"].get("train_minutes")
    meta_out = {
        "labels": json.dumps(labels), "trained": "true", "input_size": str(a.side),
        "source": "python/train.py on the earthlib/colour-science stand-in dataset (seed %d; every layer trained end "
                  "to end at %d px)" % (a.seed, a.side),
        "training": json.dumps(settings), "metrics": json.dumps(summary),
        "ood": json.dumps(stats, separators=(",", ":")),
        "friction_lower": json.dumps(lower),
    }
    save_reference(model.cpu(), a.out, meta_out)
    with open(os.path.splitext(a.out)[0] + ".log.json", "w") as f:
        json.dump({"settings": settings, "summary": summary, "friction_lower": lower, "epochs": log}, f, indent=1)
    print("wrote %s (%.1f min training, %.1f min in all)" % (a.out, minutes, (time.time() - t0) / 60))
    if a.bundle:
        import subprocess

        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        subprocess.run(["cargo", "run", "--release", "--quiet", "--", "convert", os.path.abspath(a.out),
                        "-o", os.path.abspath(a.bundle), "--f16"], cwd=root, check=True)


if __name__ == "__main__":
    main()
