"""The training curve of a python/train.py run (its .log.json): validation accuracy, spectral
MSE and friction MAE per epoch, the stage boundary and the leak schedule marked.

    python python/plot_training.py weights/rsnet-default.train-log.json -o weights/training_curve.png
"""
import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log")
    ap.add_argument("-o", "--out", default="training_curve.png")
    a = ap.parse_args()
    log = json.load(open(a.log))
    ep = log["epochs"]
    x = list(range(1, len(ep) + 1))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    s = log["settings"].get("resumed_settings", log["settings"])
    fig.suptitle("RS-Net training, %d² input, seed %d: %d epochs L_spec pretraining, then %d joint%s "
                 "(validation split, 504 patches, after every epoch)" % (s["side"], s["seed"], s["pretrain_epochs"],
                                                                        s["joint_epochs"],
                                                                        ", then %d friction head alone" % log["settings"]["friction_epochs"]
                                                                        if log["settings"].get("friction_epochs") else ""))
    series = [("val_acc", "terrain accuracy", "accuracy (fraction)", None),
              ("val_mse", "spectral MSE", "MSE (reflectance²)", "log"),
              ("val_mu_mae", "friction MAE |μ̂ − μ|", "MAE (μ, dimensionless)", None)]
    for ax, (k, title, ylabel, scale) in zip(axes, series):
        ax.plot(x, [e[k] for e in ep], "o-", ms=3, label="validation")
        ax.axvline(s["pretrain_epochs"] + 0.5, color="grey", ls="--", label="pretraining → joint")
        f0 = next((i + 1 for i, e in enumerate(ep) if e["stage"] == "friction"), None)
        if f0:
            ax.axvline(f0 - 0.5, color="tab:green", ls="-.", label="joint → friction head alone")
        leak_end = next((i + 1 for i, e in enumerate(ep) if e.get("leak", 0) == 0), None)
        if leak_end:
            ax.axvline(leak_end - 0.5, color="tab:red", ls=":", label="leak reaches 0 (plain ReLU)")
        ax.set_title(title)
        ax.set_xlabel("epoch")
        ax.set_ylabel(ylabel)
        if scale:
            ax.set_yscale(scale)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out, dpi=90)
    print("wrote", a.out)


if __name__ == "__main__":
    main()
