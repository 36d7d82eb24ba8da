"""Train RS-Net on the stand-in dataset (SPEC.md §1 training, paper §III-B).

Stage 1, spectral pretraining: MSE between predicted and target spectra (lr 1e-3).
Stage 2, heads: the task heads alone on the pretrained spectra (L_task, lr 1e-3).
Stage 3, joint training: L = α·L_task + (1-α)·L_spec, α = 0.7, with
L_task = cross-entropy (terrain head) + L1 (friction head), at lr 1e-4: at 1e-3 the task
term (≈1) swamps the spectral MSE (≈0.005) and the spectra degrade 8× within 10 epochs.
Adam with cosine decay in every stage; batch 32.

--freeze-backbone (default on a CPU): the DenseNet stem/block1/transition1/block2 is a
seeded random initialisation (torchvision's init, torch.manual_seed(seed)) whose BatchNorm
running statistics are estimated once on training images; it is run once per patch and its
x_f (160×28×28 at 224²) is cached, then reduce/fc/heads train on the cache for many epochs.
No ImageNet weights can be had offline. --end-to-end trains every layer from the images
(meant for a GPU: --device cuda).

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


def select(rows, splits):
    return [i for i, r in enumerate(rows) if r["split"] in splits]


# ------------------------------------------------------------------------- model --
def backbone_features(model, x):
    """x_f = concat(x_8, denseblock2.denselayer12 output) (SPEC §1), [B,160,28,28]."""
    b = model.backbone
    x = b.pool0(b.relu0(b.norm0(b.conv0(x))))
    x8 = b.transition1(b.denseblock1(x))
    feats, new = [x8], None
    for i in range(1, 13):
        new = getattr(b.denseblock2, "denselayer%d" % i)(feats)
        feats.append(new)
    return torch.cat([x8, new], 1)


def top_forward(model, xf):
    y = F.relu(model.reduce2(F.relu(model.reduce1(xf))))
    s = F.relu(model.fc2(F.relu(model.fc1(torch.flatten(y, 1)))))
    return s


def heads_forward(model, s):
    return model.head_terrain(s), model.head_friction(s).squeeze(-1)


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


def cached_features(model, images, batch=16, desc="backbone"):
    from tqdm import tqdm

    out = []
    with torch.no_grad():
        for i in tqdm(range(0, len(images), batch), desc=desc, unit="batch"):
            out.append(backbone_features(model, images[i:i + batch]))
    return torch.cat(out)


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
    ap.add_argument("--pretrain-epochs", type=int, default=30)
    ap.add_argument("--head-epochs", type=int, default=10, help="heads alone on the pretrained spectra, before joint")
    ap.add_argument("--joint-epochs", type=int, default=15)
    ap.add_argument("--joint-lr", type=float, default=1e-4,
                    help="joint stage: at 1e-3 the CE term (~1) swamps the spectral MSE (~0.005) and the spectra degrade")
    ap.add_argument("--cache", default="out/xf-cache.pt", help="x_f cache file (reused when it matches; '' = none)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--end-to-end", action="store_true", help="train the backbone too (no cache; for a GPU)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--bundle", default=None, metavar="FILE",
                    help="then run `cargo run --release -- convert OUT -o FILE --f16` (e.g. weights/rsnet-default.safetensors)")
    ap.add_argument("--f16-stats", action="store_true", default=True,
                    help="compute OOD statistics with f16-rounded weights (as bundled)")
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
    imgs = load_images(a.data, rows)
    y_spec = torch.from_numpy(spec)
    y_cls = torch.tensor([cidx.get(r["class"], -1) for r in rows])
    y_mu = torch.tensor([float(r["mu"]) for r in rows])

    model = RSNet(224, terrain_labels=labels, friction=True)  # torchvision init under manual_seed
    dev = torch.device(a.device)
    gen = torch.Generator().manual_seed(a.seed)
    calib = imgs[torch.tensor(tr)[torch.randperm(len(tr), generator=gen)[:256]]]
    calibrate_bn(model, calib)
    if a.f16_stats:
        round_f16_(model)  # the bundled file is f16: train the top on what the engine will compute
    model.to(dev)
    if not a.end_to_end:
        for p in model.backbone.parameters():
            p.requires_grad_(False)
        import hashlib

        img_hash = hashlib.sha256(b"".join(open(os.path.join(a.data, rows[i]["file"]), "rb").read()
                                           for i in range(0, len(rows), 97))).hexdigest()
        key = {"n": len(rows), "seed": a.seed, "files": rows[0]["file"] + rows[-1]["file"], "spec": float(spec.sum()),
               "images": img_hash, "textures": meta.get("texture_mode"),
               "f16": bool(a.f16_stats), "torch": str(torch.__version__)}
        xf = None
        if a.cache and os.path.exists(a.cache):
            c = torch.load(a.cache, weights_only=False)  # our own cache file
            if c.get("key") == key:
                xf = c["xf"].float()
                print("x_f from cache %s" % a.cache)
        if xf is None:
            xf = cached_features(model, imgs.to(dev)).cpu()
            if a.cache:
                os.makedirs(os.path.dirname(a.cache) or ".", exist_ok=True)
                torch.save({"key": key, "xf": xf}, a.cache)
        print("x_f %s ready after %.0f s" % (tuple(xf.shape), time.time() - t0))

        def spectra_of(idx):
            return top_forward(model, xf[idx].to(dev))
    else:
        def spectra_of(idx):
            return top_forward(model, backbone_features(model, imgs[idx].to(dev)))

    def evaluate(idx):
        model.eval()
        with torch.no_grad():
            mse, acc, mae = [], [], []
            for i in range(0, len(idx), 64):
                b = torch.tensor(idx[i:i + 64])
                s = spectra_of(b)
                lg, mu = heads_forward(model, s)
                mse.append(((s.cpu() - y_spec[b]) ** 2).mean(1))
                acc.append((lg.argmax(1).cpu() == y_cls[b]).float())
                mae.append((mu.cpu() - y_mu[b]).abs())
        return torch.cat(mse).mean().item(), torch.cat(acc).mean().item(), torch.cat(mae).mean().item()

    log = []

    def run_stage(name, epochs, joint, lr, heads_only=False):
        ps = [p for n, p in model.named_parameters() if p.requires_grad and (not heads_only or n.startswith("head_"))]
        opt = torch.optim.Adam(ps, lr=lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
        bar = tqdm(range(epochs), desc=name, unit="epoch")
        for ep in bar:
            model.train()
            if not a.end_to_end:
                model.backbone.eval()
            perm = torch.tensor(tr)[torch.randperm(len(tr), generator=gen)]
            tot = 0.0
            for i in range(0, len(perm), a.batch):
                b = perm[i:i + a.batch]
                if heads_only:
                    with torch.no_grad():
                        s = spectra_of(b)
                else:
                    s = spectra_of(b)
                l_spec = F.mse_loss(s, y_spec[b].to(dev))
                if joint:
                    lg, mu = heads_forward(model, s)
                    l_task = F.cross_entropy(lg, y_cls[b].to(dev)) + F.l1_loss(mu, y_mu[b].to(dev))
                    loss = l_task if heads_only else ALPHA * l_task + (1 - ALPHA) * l_spec
                else:
                    loss = l_spec
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(b)
            sched.step()
            vm, vacc, vmae = evaluate(va)
            log.append({"stage": name, "epoch": ep, "train_loss": tot / len(tr), "val_mse": vm, "val_acc": vacc, "val_mu_mae": vmae})
            bar.set_postfix(loss="%.4g" % (tot / len(tr)), val_mse="%.4g" % vm, acc="%.3f" % vacc, mae="%.3f" % vmae)

    run_stage("pretrain", a.pretrain_epochs, joint=False, lr=a.lr)
    run_stage("heads", a.head_epochs, joint=True, lr=a.lr, heads_only=True)
    run_stage("joint", a.joint_epochs, joint=True, lr=a.joint_lr)
    minutes = (time.time() - t0) / 60

    # OOD statistics from the training split's x_f statistics (f16-rounded backbone, as bundled).
    model.eval()
    if a.f16_stats:
        round_f16_(model)  # the backbone already is; cached x_f stays exact
    with torch.no_grad():
        if a.end_to_end:
            feats = torch.cat([xf_stats(backbone_features(model, imgs[torch.tensor(tr[i:i + 64])].to(dev))).cpu()
                               for i in range(0, len(tr), 64)]).numpy()
        else:
            feats = xf_stats(xf[torch.tensor(tr)]).numpy()
    stats = ood_stats(feats, np.array([cidx[rows[i]["class"]] for i in tr]), labels)
    print("OOD statistics: k = %d, training p99 %.2f" % (stats["k"], stats["train_p99"]))
    vm, vacc, vmae = evaluate(va)
    summary = {"val_mse": vm, "val_acc": vacc, "val_mu_mae": vmae, "train_minutes": round(minutes, 1)}
    print(json.dumps(summary))
    settings = {"seed": a.seed, "pretrain_epochs": a.pretrain_epochs, "head_epochs": a.head_epochs,
                "joint_epochs": a.joint_epochs, "batch": a.batch, "lr": a.lr, "joint_lr": a.joint_lr, "optimizer": "Adam + cosine decay", "alpha": ALPHA,
                "backbone": "trained end to end" if a.end_to_end else
                "frozen seeded random init (torchvision init, torch.manual_seed(%d)), BN statistics from 256 training patches" % a.seed}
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
