"""Paper Table I and Figs. 9/12 on the stand-in dataset: evaluates the bundled RS-Net
(weights/rsnet-default.safetensors) and the two baselines (weights/baselines/) on the seeded
validation split.

Prints: spectral MSE mean ± std (per-patch MSE over 1550 bands, then mean and std over the
validation patches) for RS-Net, U-Net and SRCNN; the roughness of RS-Net's spectra (mean
|s[b+1] − s[b]|, against the targets') and its dead bands (0 for every patch); RS-Net's
terrain confusion matrix and per-class accuracy; friction MAE; the OOD score's AUROC
(validation vs held-out classes). --rescale F scores RS-Net on the patches seen at F×
magnification (train.rescale_crop, = rsnet eval --rescale F); the baselines stay unscaled.
Writes into --out: confusion.png, heldout_spectra.png, val_spectra.png, metrics.json.
With --json the last line printed is
    {"rsnet": {"mse_mean":..,"mse_std":.., ...}, "unet": {...}, "srcnn": {...}}

    python python/evaluate.py [--data data/generated] [--json]
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

import baselines
from rsnet_ref import RSNet
from train import auroc, load_images, load_index, load_rgb, ood_score, preprocess_array, rescale_crop, select, xf_stats


def load_rsnet(path):
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(path, "pt") as f:
        meta = f.metadata() or {}
    labels = json.loads(meta["labels"]) if meta.get("labels") else None
    sd = {k: v.float() for k, v in load_file(path).items()}
    m = RSNet(int(meta.get("input_size", 224)), terrain_labels=labels, friction="head_friction.0.weight" in sd)
    missing, unexpected = m.load_state_dict(sd, strict=False)
    later = ("backbone.transition2", "backbone.transition3", "backbone.denseblock3", "backbone.denseblock4", "backbone.norm5")
    bad = [k for k in missing if not k.endswith("num_batches_tracked") and not k.startswith(later)]
    if bad or unexpected:
        raise ValueError("%s: missing %s, unexpected %s" % (path, bad[:5], unexpected[:5]))
    return m.eval(), meta, labels


def run_rsnet(model, x, batch=16):
    spec, probs, mu, feats = [], [], [], []
    with torch.no_grad():
        for i in range(0, len(x), batch):
            o = model.forward_all(x[i:i + batch])
            spec.append(o["spectrum"])
            feats.append(xf_stats(o["xf"]))
            if "terrain_probs" in o:
                probs.append(o["terrain_probs"])
            if "friction" in o:
                mu.append(o["friction"])
    cat = lambda v: torch.cat(v).numpy() if v else None  # noqa: E731
    return cat(spec), cat(probs), cat(mu), cat(feats)


def confusion_png(path, cm, labels, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.6), dpi=110)
    norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    fig.colorbar(im, ax=ax, label="fraction of the true class's patches")
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            ax.text(j, i, str(cm[i, j]), ha="center", va="center", color="white" if norm[i, j] > 0.5 else "black")
    ax.set_xticks(range(len(labels)), labels, rotation=30)
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    ax.set_title(title + " (numbers: patches)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def spectra_png(path, wl, groups, kind, ncols=3):
    """Per class, a few target spectra (solid) and RS-Net's predictions (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    nrows = (len(groups) + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows + 0.5), dpi=110, squeeze=False)
    for ax in axes.flat[len(groups):]:
        ax.axis("off")
    for ax, (name, truth, pred) in zip(axes.flat, groups):
        for k in range(len(truth)):
            ax.plot(wl, truth[k], color="C%d" % k, lw=1.2)
            ax.plot(wl, pred[k], color="C%d" % k, lw=1.2, ls="--")
        ax.set_title("%s (%s)" % (name, kind), fontsize=10)
        ax.set_xlabel("wavelength (nm)")
        ax.set_ylabel("reflectance (0-1)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color="k", lw=1.2), Line2D([], [], color="k", lw=1.2, ls="--")]
    fig.suptitle("RS-Net spectra vs targets, %s classes (3 patches each, one colour per patch)" % kind,
                 fontsize=11, y=0.99)
    top = 1 - 0.75 / fig.get_figheight()
    fig.legend(handles, ["target (measured reflectance)", "RS-Net prediction"], loc="upper center", ncol=2,
               fontsize=9, frameon=False, bbox_to_anchor=(0.5, top + 0.3 / fig.get_figheight()))
    fig.tight_layout(rect=(0, 0, 1, top))
    fig.savefig(path)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data/generated")
    ap.add_argument("--weights", default="weights/rsnet-default.safetensors")
    ap.add_argument("--baselines", default="weights/baselines")
    ap.add_argument("--out", default="out/eval")
    ap.add_argument("--split", default="val", help="split(s) to score, comma-separated (default val)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--rescale", type=float, default=1.0, metavar="F",
                    help="score RS-Net on the patches seen at F x magnification (as rsnet eval --rescale)")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    os.makedirs(a.out, exist_ok=True)

    rows, spec, meta = load_index(a.data)
    va = select(rows, tuple(a.split.split(",")))
    ho = select(rows, ("heldout",))
    log = lambda *s: print(*s, file=sys.stderr if a.json else sys.stdout)  # noqa: E731

    model, wmeta, labels = load_rsnet(a.weights)
    side = model.input_size  # the network's own input side (64 for the bundled default)
    if a.rescale == 1.0:
        x_in = load_images(a.data, [rows[i] for i in va + ho], side)
    else:
        x_in = torch.stack([preprocess_array(rescale_crop(img, a.rescale), side)
                            for img in load_rgb(a.data, [rows[i] for i in va + ho])])
    s_all, p_all, mu_all, f_all = run_rsnet(model, x_in)
    nv = len(va)
    y = spec[va]
    mse = ((s_all[:nv] - y) ** 2).mean(1)
    rough = np.abs(np.diff(s_all[:nv], axis=1)).mean(1)
    res = {"rsnet": {"mse_mean": float(mse.mean()), "mse_std": float(mse.std(ddof=1)) if nv > 1 else 0.0, "n": nv,
                     "rescale": a.rescale, "roughness_mean": float(rough.mean()),
                     "target_roughness_mean": float(np.abs(np.diff(y, axis=1)).mean(1).mean()),
                     "dead_bands": [int(b) for b in np.nonzero((s_all[:nv] <= 0).all(0))[0]]}}

    x64 = load_images(a.data, [rows[i] for i in va], baselines.SIZE)
    for arch in ("unet", "srcnn"):
        p = os.path.join(a.baselines, arch + ".safetensors")
        if not os.path.exists(p):
            log("missing %s: run python/baselines.py" % p)
            continue
        bm, _ = baselines.load_baseline(p)
        e = ((baselines.predict(bm, x64).numpy() - y) ** 2).mean(1)
        res[arch] = {"mse_mean": float(e.mean()), "mse_std": float(e.std(ddof=1)) if nv > 1 else 0.0, "n": nv}

    log("Table I - spectral MSE on the %s split (%d patches), mean ± std over patches%s" % (
        a.split, nv, "" if a.rescale == 1.0 else "; RS-Net on patches rescaled %gx, baselines unscaled" % a.rescale))
    for k, name in (("srcnn", "SRCNN"), ("unet", "U-Net regression"), ("rsnet", "RS-Net")):
        if k in res:
            log("  %-18s %.5f ± %.5f" % (name, res[k]["mse_mean"], res[k]["mse_std"]))

    r = res["rsnet"]
    log("RS-Net roughness mean|s[b+1]-s[b]| %.3g (targets %.3g, %.1fx); bands 0 for every patch: %d" % (
        r["roughness_mean"], r["target_roughness_mean"], r["roughness_mean"] / r["target_roughness_mean"],
        len(r["dead_bands"])))
    wl = np.linspace(meta["wavelength_nm"][0], meta["wavelength_nm"][1], spec.shape[1])
    groups = []
    for c in labels or []:
        m = [j for j, i in enumerate(va) if rows[i]["class"] == c][:3]
        if m:
            groups.append((c, spec[[va[j] for j in m]], s_all[:nv][m]))
    if groups:
        spectra_png(os.path.join(a.out, "val_spectra.png"), wl, groups, "validation")
    if p_all is not None and labels:
        cidx = {c: i for i, c in enumerate(labels)}
        t = np.array([cidx.get(rows[i]["class"], -1) for i in va])
        pred = p_all[:nv].argmax(1)
        keep = t >= 0
        k = len(labels)
        cm = np.zeros((k, k), dtype=int)
        for ti, pi in zip(t[keep], pred[keep]):
            cm[ti, pi] += 1
        per = {labels[c]: float(cm[c, c] / cm[c].sum()) if cm[c].sum() else None for c in range(k)}
        r["accuracy"] = float((pred[keep] == t[keep]).mean()) if keep.any() else None
        r["per_class_accuracy"] = per
        r["confusion"] = cm.tolist()
        r["labels"] = labels
        confusion_png(os.path.join(a.out, "confusion.png"), cm, labels, "RS-Net terrain, %s split" % a.split)
        log("Terrain (rows true, columns predicted):")
        log("  %-9s " % "" + " ".join("%8s" % l for l in labels) + "   accuracy")
        for c in range(k):
            acc = per[labels[c]]
            log("  %-9s " % labels[c] + " ".join("%8d" % v for v in cm[c]) + "   %s" % ("%.3f" % acc if acc is not None else "-"))
        log("  overall accuracy %.3f  (confusion.png)" % r["accuracy"])
    if mu_all is not None:
        mu_t = np.array([float(rows[i]["mu"]) for i in va + ho])
        err = np.abs(mu_all - mu_t)
        r["friction_mae"] = float(err[:nv].mean())
        if ho:
            r["friction_mae_heldout"] = float(err[nv:].mean())
        log("Friction MAE: %.4f (%s)%s" % (r["friction_mae"], a.split,
            ", %.4f (held-out classes)" % r["friction_mae_heldout"] if ho else ""))
        # per class: what a friction-cone controller feels is the ratio mu_hat / mu
        r["friction_per_class"] = {}
        for c in list(labels or []) + list(meta["heldout_classes"]):
            m = [j for j, i in enumerate(va + ho) if rows[i]["class"] == c]
            if not m:
                continue
            ratio = mu_all[m] / mu_t[m]
            r["friction_per_class"][c] = {
                "n": len(m), "mu": float(mu_t[m][0]), "mae": float(err[m].mean()),
                "mean_rel_error": float((err[m] / mu_t[m]).mean()),
                "mu_hat_median": float(np.median(mu_all[m])), "mu_hat_max": float(mu_all[m].max()),
                "ratio_p90": float(np.percentile(ratio, 90)), "frac_ratio_le_1_6": float((ratio <= 1.6).mean())}
        if "friction_lower" in wmeta and p_all is not None:
            # mu_lo = max(0, mu_hat - m_k), k the predicted class (rsnet::friction_bound)
            fl = json.loads(wmeta["friction_lower"])
            marg = np.array(fl["class_margins"] or [fl["margin"]] * p_all.shape[1])
            mu_lo = np.maximum(0.0, mu_all - marg[p_all.argmax(1)])
            cov = mu_t >= mu_lo - 1e-6
            r["friction_lo"] = {"coverage": float(cov[:nv].mean()), "target_coverage": fl["coverage"],
                                "mean_gap": float((mu_all - mu_lo)[:nv].mean()),
                                "per_class_coverage": {c: float(cov[[j for j, i in enumerate(va) if rows[i]["class"] == c]].mean())
                                                       for c in (labels or []) if any(rows[i]["class"] == c for i in va)}}
            log("mu_lo coverage (mu >= mu_lo) on %s: %.3f (target %.2f), mean mu_hat - mu_lo %.3f"
                % (a.split, r["friction_lo"]["coverage"], fl["coverage"], r["friction_lo"]["mean_gap"]))
        log("Friction per class (mu_hat / mu <= 1.6: what the quadruped's estimated-mu controller survives):")
        for c, v in r["friction_per_class"].items():
            log("  %-11s mu %.2f  MAE %.3f  rel %.2f  mu_hat median %.3f max %.3f  ratio p90 %.2f  ratio<=1.6 %.3f (n %d)"
                % (c, v["mu"], v["mae"], v["mean_rel_error"], v["mu_hat_median"], v["mu_hat_max"], v["ratio_p90"],
                   v["frac_ratio_le_1_6"], v["n"]))
    if "ood" in wmeta and ho:
        st = json.loads(wmeta["ood"])
        sc = ood_score(st, f_all)
        r["ood_auroc"] = auroc(sc[:nv], sc[nv:])
        r["ood_auroc_per_class"] = {}
        for c in meta["heldout_classes"]:
            m = [j for j, i in enumerate(ho) if rows[i]["class"] == c]
            if m:
                r["ood_auroc_per_class"][c] = auroc(sc[:nv], sc[nv:][m])
        r["ood_median"] = {"val": float(np.median(sc[:nv])), "heldout": float(np.median(sc[nv:]))}
        log("OOD score AUROC (%s vs held-out classes): %.3f  per class %s" % (
            a.split, r["ood_auroc"], {k: round(v, 3) for k, v in r["ood_auroc_per_class"].items()}))
    if ho:
        groups = []
        for c in meta["heldout_classes"]:
            m = [j for j, i in enumerate(ho) if rows[i]["class"] == c][:3]
            if m:
                groups.append((c, spec[[ho[j] for j in m]], s_all[nv:][m]))
        ho_mse = ((s_all[nv:] - spec[ho]) ** 2).mean(1)
        r["heldout_mse_mean"] = float(ho_mse.mean())
        spectra_png(os.path.join(a.out, "heldout_spectra.png"), wl, groups, "held-out")
        log("Held-out classes spectral MSE %.5f (heldout_spectra.png)" % r["heldout_mse_mean"])
    with open(os.path.join(a.out, "metrics.json"), "w") as f:
        json.dump(res, f, indent=1)
    if a.json:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
