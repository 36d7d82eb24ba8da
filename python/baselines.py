"""Paper Table I baselines: SRCNN and U-Net regression with their final layers replaced by a
fully connected head to the 1550 bands, trained on the same terms as RS-Net (python/train.py):
the same seeded train split (the μ_lo calibration rows held out too), the same views (a fresh
random view of every patch at every step — offset anywhere, wrapped or mirrored, flips,
transpose, scale — drawn by train.view_batch with the same seeds, so both see the same pixels),
the same spectral loss (MSE + λ·band-slope term, --smooth), Adam with cosine decay, the same
epoch budget (--epochs, default RS-Net's pretraining + joint epochs) and the same stopping rule
(none: the last epoch's weights are kept, as for RS-Net).

To keep the committed checkpoints small (< 1 MB each, f16) both pool their last feature map
(adaptive average pooling: SRCNN to 32×3×3, U-Net to 16×4×4) before the FC head, and both
run on the 64×64 patches as rendered (the engine's 224² resize adds nothing for a network
trained from scratch and would cost 12× the compute on this CPU). Output ReLU like RS-Net.

    python python/baselines.py                      # -> weights/baselines/{srcnn,unet}.safetensors
"""
import argparse
import json
import os
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from train import calib_rows, init_mean_output, load_index, load_images, load_rgb, select, spectral_loss, view_batch

N_BANDS = 1550
SIZE = 64
EPOCHS = 50  # python/train.py's default --pretrain-epochs (10) + --joint-epochs (40)


class SRCNN(nn.Module):
    """Dong et al. 2014 (9-1-5): the last 5×5 reconstruction conv is replaced by pooling + FC."""

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 9, padding=4)
        self.conv2 = nn.Conv2d(64, 32, 1)
        self.fc = nn.Linear(32 * 3 * 3, N_BANDS)

    def forward(self, x):
        y = F.relu(self.conv2(F.relu(self.conv1(x))))
        return F.relu(self.fc(torch.flatten(F.adaptive_avg_pool2d(y, 3), 1)))


def _double(cin, cout):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                         nn.Conv2d(cout, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class UNet(nn.Module):
    """A 3-level U-Net (16-32-64 channels); the final 1×1 conv is replaced by pooling + FC."""

    def __init__(self):
        super().__init__()
        self.e1, self.e2, self.b = _double(3, 16), _double(16, 32), _double(32, 64)
        self.u2, self.d2 = nn.ConvTranspose2d(64, 32, 2, stride=2), _double(64, 32)
        self.u1, self.d1 = nn.ConvTranspose2d(32, 16, 2, stride=2), _double(32, 16)
        self.fc = nn.Linear(16 * 4 * 4, N_BANDS)

    def forward(self, x):
        e1 = self.e1(x)
        e2 = self.e2(F.max_pool2d(e1, 2))
        b = self.b(F.max_pool2d(e2, 2))
        d2 = self.d2(torch.cat([self.u2(b), e2], 1))
        d1 = self.d1(torch.cat([self.u1(d2), e1], 1))
        return F.relu(self.fc(torch.flatten(F.adaptive_avg_pool2d(d1, 4), 1)))


ARCHS = {"srcnn": SRCNN, "unet": UNet}


def load_baseline(path):
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(path, "pt") as f:
        meta = f.metadata()
    m = ARCHS[meta["arch"]]()
    missing, unexpected = m.load_state_dict({k: v.float() for k, v in load_file(path).items()}, strict=False)
    if unexpected or any(not k.endswith("num_batches_tracked") for k in missing):
        raise ValueError("%s: missing %s, unexpected %s" % (path, missing, unexpected))
    return m.eval(), meta


def predict(model, x, batch=64):
    with torch.no_grad():
        return torch.cat([model(x[i:i + batch]) for i in range(0, len(x), batch)])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data/generated")
    ap.add_argument("--out", default="weights/baselines")
    ap.add_argument("--arch", choices=["srcnn", "unet", "all"], default="all")
    ap.add_argument("--epochs", type=int, default=EPOCHS, help="RS-Net's budget (python/train.py's pretrain + joint epochs)")
    ap.add_argument("--scale-prob", type=float, default=0.5, help="as python/train.py")
    ap.add_argument("--calib-frac", type=float, default=0.1, help="as python/train.py (rows held out of training)")
    ap.add_argument("--smooth", type=float, default=100.0, help="λ of the band-slope term, as python/train.py")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    from safetensors.torch import save_file
    from tqdm import tqdm

    rows, spec, _ = load_index(a.data)
    tr_all, va = select(rows, ("train",)), select(rows, ("val",))
    cal = set(calib_rows(rows, tr_all, a.calib_frac, a.seed))
    tr = [i for i in tr_all if i not in cal]  # the rows RS-Net trains on
    x = load_images(a.data, rows, SIZE)
    y = torch.from_numpy(spec)
    rgb = load_rgb(a.data, rows)
    os.makedirs(a.out, exist_ok=True)
    for arch in (["srcnn", "unet"] if a.arch == "all" else [a.arch]):
        torch.manual_seed(a.seed)
        gen = torch.Generator().manual_seed(a.seed)
        m = ARCHS[arch]()
        init_mean_output(m.fc, y[tr].mean(0))  # as RS-Net's fc2: no band starts (and stays) closed
        opt = torch.optim.Adam(m.parameters(), lr=a.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, a.epochs)
        t0 = time.time()
        bar = tqdm(range(a.epochs), desc=arch, unit="epoch")
        for ep in bar:
            m.train()
            perm = torch.randperm(len(tr), generator=gen)
            tot = 0.0
            for i in range(0, len(perm), a.batch):
                b = torch.tensor(tr)[perm[i:i + a.batch]]
                if len(b) < 2:  # BatchNorm needs two samples (as train.py)
                    continue
                # the epoch index as train.py counts it, so the views are the same pixels
                loss = spectral_loss(m(view_batch(a.seed, ep, b.tolist(), rgb, SIZE, a.scale_prob)), y[b], a.smooth)
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(b)
            sched.step()
            m.eval()
            vm = ((predict(m, x[va]) - y[va]) ** 2).mean(1)
            bar.set_postfix(loss="%.4g" % (tot / len(tr)), val_mse="%.4g" % vm.mean().item())
        m.eval()
        vm = ((predict(m, x[va]) - y[va]) ** 2).mean(1)
        info = {"val_mse_mean": vm.mean().item(), "val_mse_std": vm.std().item(), "train_minutes": round((time.time() - t0) / 60, 1)}
        sd = {k: v.detach().half().contiguous() for k, v in m.state_dict().items() if v.is_floating_point()}
        save_file(sd, os.path.join(a.out, arch + ".safetensors"), metadata={
            "arch": arch, "input_size": str(SIZE), "bands": str(N_BANDS), "dtype": "f16",
            "training": json.dumps({"epochs": a.epochs, "batch": a.batch, "lr": a.lr, "seed": a.seed,
                                    "loss": "mse + %g * band-slope mse" % a.smooth,
                                    "views": "python/train.py's view_batch (fresh random view per step, scale p=%g)" % a.scale_prob,
                                    "optimizer": "Adam + cosine decay", "stopping": "last epoch"}),
            "metrics": json.dumps(info)})
        print(arch, json.dumps(info))


if __name__ == "__main__":
    main()
