"""Build the RS-Net stand-in dataset from real reflectance spectra (SPEC.md §2).

VAST is not available, so each sample is *rendered*: a measured reflectance spectrum
(earthlib) is seen through a real camera's spectral sensitivity (colour-science, NPL
measurements of a Nikon D5100 and a Sigma SD Merrill) under a varied illuminant (CIE
daylights, A, fluorescents, black bodies) with imperfect white balance, a varied exposure,
a grey-level texture of the material's kind (python/textures.py: scikit-image CC0
photographs for grass, gravel and tile, procedural ones for the rest) and shot/read noise, then gamma
encoded and quantised to an 8-bit RGB PNG. Its target is the same reflectance resampled to
the 1550 bands of SPEC §1 (427.6-1061.6 nm, linear grid) and clamped to [0, 1] - what VAST's
dark/white-normalised counts estimate.

Output (a directory; Python and Rust read it):
    index.csv     file,class,split,mu,mu_source,spectrum,camera,illuminant,exposure
                  (row i <-> row i of spectra.f32; split in train|val|heldout)
    spectra.f32   little-endian float32 [N, 1550], no header
    meta.json     bands, wavelength grid, classes, held-out classes, seed, sources, counts
    img/*.png     RGB8 patches (--size px, default 64)

    python python/make_dataset.py                       # -> data/generated (about 1 min)
    python python/make_dataset.py --subset data/test_subset --subset-per-class 8

Deterministic for a given seed and library versions (numpy Generator PCG64, seed 7).
"""
import argparse
import csv
import json
import os
import re
import shutil

import numpy as np
from PIL import Image

import textures

BANDS = 1550
WL_FIRST, WL_LAST = 427.6, 1061.6

# class -> earthlib (LEVEL_2, LEVEL_3) selections.
CLASSES = {
    "asphalt": [("built", "asphalt"), ("built", "road"), ("built", "parking_lot"), ("built", "driveway")],
    "grass": [("vegetation", "canopy")],
    "sand": [("bare", "sand")],
    "soil": [("bare", "soil"), ("bare", "dirt")],
    "tile": [("built", "tile")],
    # low-friction stand-in: measured metal-roof and painted-surface spectra seen as smooth
    # plates under an oil or water film (texture: textures.slick_plate + an additive sheen)
    "slick_plate": [("built", "metal"), ("built", "paint")],
    # held out (paper §IV: concrete, gravel and mulch are among its held-out classes)
    "concrete": [("built", "concrete_tile"), ("built", "sidewalk")],
    "gravel": [("built", "gravel"), ("bare", "gravel")],
    "mulch": [("npv", "bark"), ("npv", "litter")],
}
TRAIN_CLASSES = ["asphalt", "grass", "sand", "soil", "tile", "slick_plate"]
HELDOUT_CLASSES = ["concrete", "gravel", "mulch"]

# Friction coefficient per class, with its source (SPEC §2).
MU = {
    "asphalt": (0.74, "Brandao et al. 2016 (arXiv 1706.08685) asphalt 0.74+-0.12; EF-Net table asphalt 0.74"),
    "grass": (0.53, "Brandao et al. 2016 grass 0.53+-0.10"),
    "tile": (0.70, "EF-Net table (authors' lookup) tile 0.7"),
    "concrete": (0.80, "EF-Net table concrete 0.8"),
    "gravel": (0.80, "EF-Net table stone/gravel 0.8; Brandao et al. 2016 rock 0.80+-0.08"),
    "sand": (0.60, "assumption: no sand value in SPEC's tables; loose granular ground; below paved and gravel"),
    "soil": (0.65, "assumption: no soil value in SPEC's tables; between grass (0.53) and gravel (0.80)"),
    "mulch": (0.55, "assumption: no mulch/bark value in SPEC's tables; close to grass (0.53)"),
    "slick_plate": (0.10, "assumption: a foot on an oiled or wet smooth metal/painted plate; set to the EF-Net "
                          "table's ice 0.1, the one low-friction entry in the tables used (the paper samples mu "
                          "down to 0.05); not a measurement"),
}

ILLUMINANTS = ["D50", "D55", "D65", "D75", "A", "FL2", "FL7", "FL11", "bb2800", "bb4000", "bb5500", "bb7500"]
CAMERAS = ["Nikon 5100 (NPL)", "Sigma SDMerill (NPL)"]


def wavelength_grid():
    """The 1550 target bands (nm): same linear grid as rsnet::model::config::wavelength_nm."""
    i = np.arange(BANDS, dtype=np.float32)
    return np.float32(WL_FIRST) + (np.float32(WL_LAST) - np.float32(WL_FIRST)) * i / np.float32(BANDS - 1)


def load_earthlib():
    import earthlib
    import pandas as pd

    d = os.path.join(os.path.dirname(earthlib.__file__), "data")
    hdr = open(os.path.join(d, "spectra.sli.hdr")).read()
    wl = np.array([float(x) for x in re.search(r"wavelength = \{([^}]*)\}", hdr).group(1).split(",")]) * 1000.0
    meta = pd.read_csv(os.path.join(d, "spectra.csv"))
    refl = np.fromfile(os.path.join(d, "spectra.sli"), dtype="<f4").reshape(len(meta), len(wl))
    return wl, meta, refl


def render_setup():
    import colour

    shape = colour.SpectralShape(400, 700, 5)
    wl = np.arange(400, 705, 5, dtype=np.float64)
    cams = {}
    for c in CAMERAS:
        m = colour.MSDS_CAMERA_SENSITIVITIES[c].copy().align(shape, extrapolator_kwargs={"method": "Constant", "left": 0, "right": 0})
        cams[c] = np.clip(np.asarray(m.values, dtype=np.float64), 0, None)  # [61, 3]
    ills = {}
    for name in ILLUMINANTS:
        if name.startswith("bb"):
            sd = colour.sd_blackbody(float(name[2:]), shape)
        else:
            sd = colour.SDS_ILLUMINANTS[name].copy().align(shape)
        v = np.asarray(sd.values, dtype=np.float64)
        ills[name] = v / v.max()
    return wl, cams, ills


def srgb_encode(v):
    v = np.clip(v, 0, 1)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1 / 2.4) - 0.055)


def render(rng, refl_vis, cams, ills, texture, size):
    """refl_vis: reflectance on the 400..700/5 nm grid; texture(rng) -> (field, name).
    Returns (uint8 [H,W,3], info)."""
    cam = CAMERAS[rng.integers(len(CAMERAS))]
    ill = ILLUMINANTS[rng.integers(len(ILLUMINANTS))]
    S, E = cams[cam], ills[ill]
    white = (E[:, None] * S).sum(0)
    rgb = ((refl_vis * E)[:, None] * S).sum(0) / white  # perfectly white-balanced camera RGB
    wb_err = np.exp(rng.normal(0, 0.06, 3))  # imperfect auto white balance
    exposure = float(np.exp(rng.uniform(np.log(0.8), np.log(1.25))))
    lin = rgb * wb_err * exposure * 1.6  # 1.6: a mid-grey (18 %) lands near sRGB 0.45
    tex, tname, sheen = texture(rng)
    img = tex[:, :, None] * lin[None, None, :]
    if sheen is not None:  # specular reflection of the film: the illuminant's colour (white after WB)
        img = img + sheen[:, :, None] * (wb_err * exposure * 1.6)[None, None, :]
    # shot noise (full well ~ 2000 e- at 1.0) + read noise
    full_well = rng.uniform(800, 4000)
    img = img + rng.normal(0, 1, img.shape) * np.sqrt(np.clip(img, 0, None) / full_well) + rng.normal(0, 0.003, img.shape)
    out = np.round(srgb_encode(img) * 255).astype(np.uint8)
    return out, {"camera": cam, "illuminant": ill, "exposure": round(exposure, 4), "texture": tname}


def select(meta, refl, cls):
    m = np.zeros(len(meta), bool)
    for l2, l3 in CLASSES[cls]:
        m |= (meta.LEVEL_2 == l2).to_numpy() & (meta.LEVEL_3 == l3).to_numpy()
    idx = np.nonzero(m)[0]
    return idx


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="data/generated")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--per-class", type=int, default=280, help="samples per training class")
    ap.add_argument("--per-heldout", type=int, default=120, help="samples per held-out class")
    ap.add_argument("--max-spectra", type=int, default=160, help="distinct spectra used per class (at most)")
    ap.add_argument("--size", type=int, default=64, help="patch side in pixels")
    ap.add_argument("--val-frac", type=float, default=0.3)
    ap.add_argument("--subset", default=None, help="also write a small subset (val + heldout rows) here")
    ap.add_argument("--subset-per-class", type=int, default=8)
    ap.add_argument("--textures", choices=("material", "random"), default="material",
                    help="material: each class its own kind of texture (python/textures.py); "
                         "random: one of three photographs for any class (no texture cue; ablation)")
    a = ap.parse_args()

    rng = np.random.default_rng(a.seed)
    wl_e, meta, refl = load_earthlib()
    wl_r, cams, ills = render_setup()
    photos = textures.load_photos()
    grid = wavelength_grid().astype(np.float64)

    if os.path.isdir(a.out):
        shutil.rmtree(a.out)
    os.makedirs(os.path.join(a.out, "img"))
    rows, targets, counts = [], [], {}
    for cls in TRAIN_CLASSES + HELDOUT_CLASSES:
        idx = select(meta, refl, cls)
        idx = rng.permutation(idx)[: a.max_spectra]
        n_spec = len(idx)
        # spectrum-disjoint split: a source spectrum is in train or val, never both
        n_val = max(1, int(round(a.val_frac * n_spec)))
        heldout = cls in HELDOUT_CLASSES
        n = a.per_heldout if heldout else a.per_class
        # as many samples per spectrum as evenly as possible; 70/30 of samples follows spectra
        spec_split = {int(s): ("heldout" if heldout else ("val" if k < n_val else "train")) for k, s in enumerate(idx)}
        if heldout:
            assign = [int(idx[k % n_spec]) for k in range(n)]
        else:
            n_v = int(round(a.val_frac * n))
            vs, ts = idx[:n_val], idx[n_val:]
            assign = [int(vs[k % len(vs)]) for k in range(n_v)] + [int(ts[k % len(ts)]) for k in range(n - n_v)]
        counts[cls] = {"spectra": int(n_spec), "samples": n}
        for k, s in enumerate(assign):
            r = np.clip(refl[s].astype(np.float64), 0, None)
            r_vis = np.interp(wl_r, wl_e, r)
            if a.textures == "material":
                tex = lambda g: textures.material_texture(g, cls, photos, a.size)  # noqa: E731
            else:
                tex = lambda g: textures.random_texture(g, photos, a.size)  # noqa: E731
            img, info = render(rng, r_vis, cams, ills, tex, a.size)
            target = np.clip(np.interp(grid, wl_e, r), 0, 1).astype("<f4")
            fname = "img/%s_%04d.png" % (cls, k)
            Image.fromarray(img, "RGB").save(os.path.join(a.out, fname), optimize=False)
            mu, src = MU[cls]
            rows.append({"file": fname, "class": cls, "split": spec_split[s], "mu": "%.2f" % mu, "mu_source": src,
                         "spectrum": meta.NAME[s], "camera": info["camera"], "illuminant": info["illuminant"],
                         "exposure": info["exposure"], "texture": info["texture"]})
            targets.append(target)
        print("%-9s %4d spectra, %4d samples%s" % (cls, n_spec, n, " (held out)" if heldout else ""))
    write(a.out, rows, np.stack(targets), a, counts)
    if a.subset:
        sub = []
        srng = np.random.default_rng(a.seed + 1)
        for cls in TRAIN_CLASSES + HELDOUT_CLASSES:
            cand = [i for i, r in enumerate(rows) if r["class"] == cls and r["split"] in ("val", "heldout")]
            sub += sorted(srng.choice(cand, size=min(a.subset_per_class, len(cand)), replace=False).tolist())
        if os.path.isdir(a.subset):
            shutil.rmtree(a.subset)
        os.makedirs(os.path.join(a.subset, "img"))
        for i in sub:
            shutil.copyfile(os.path.join(a.out, rows[i]["file"]), os.path.join(a.subset, rows[i]["file"]))
        write(a.subset, [rows[i] for i in sub], np.stack([targets[i] for i in sub]), a, counts, subset_of=a.out)
        print("subset: %d samples -> %s" % (len(sub), a.subset))
    print("%d samples -> %s" % (len(rows), a.out))


def write(out, rows, targets, a, counts, subset_of=None):
    assert targets.shape[1] == BANDS and targets.dtype == np.dtype("<f4")
    with open(os.path.join(out, "index.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    targets.tofile(os.path.join(out, "spectra.f32"))
    meta = {
        "format": "rsnet-dataset-v1", "bands": BANDS, "wavelength_nm": [WL_FIRST, WL_LAST],
        "classes": TRAIN_CLASSES, "heldout_classes": HELDOUT_CLASSES, "seed": a.seed,
        "size": a.size, "samples": len(rows), "counts": counts,
        "splits": {s: sum(r["split"] == s for r in rows) for s in ("train", "val", "heldout")},
        "mu": {k: {"value": v[0], "source": v[1]} for k, v in MU.items()},
        "target": "earthlib reflectance, linearly interpolated to the 1550-band grid, clamped to [0,1]",
        "sources": {"spectra": "earthlib 1.1.0 (MIT)", "cameras": "colour-science 0.4.7 (BSD-3), NPL camera sensitivities",
                    "textures": "scikit-image 0.26 data grass/gravel/brick (CC0) and python/textures.py procedural"},
        "texture_mode": a.textures,
    }
    if subset_of:
        meta["subset_of"] = subset_of
    with open(os.path.join(out, "meta.json"), "w") as f:
        json.dump(meta, f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main()
