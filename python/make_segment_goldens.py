"""Reference boundary maps from scikit-image's SLIC and Felzenszwalb for the Rust segmenters'
tests (tests/perception_segmenters.rs compares boundaries, not labels).

Writes into tests/data/segmenters/: each input image (small PNGs: two scikit-image sample
photographs scaled down, and a mosaic of committed test-subset patches), and for each a
boundary map per method (8-bit PNG, 255 where the pixel's right or lower neighbour is in
another segment — the same rule as `Segmentation::boundaries`). The parameters are in
PARAMS; the Rust test uses the same ones.

    /work/venv/bin/python python/make_segment_goldens.py
"""

import json
from pathlib import Path

import numpy as np
from PIL import Image
from skimage import data
from skimage.segmentation import felzenszwalb, slic
from skimage.transform import resize

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "tests" / "data" / "segmenters"
PARAMS = {
    "slic": {"n_segments": 100, "compactness": 10.0, "max_num_iter": 10},
    "felzenszwalb": {"scale": 100.0, "sigma": 0.8, "min_size": 20},
}


def boundaries(labels):
    b = np.zeros(labels.shape, dtype=bool)
    b[:, :-1] |= labels[:, :-1] != labels[:, 1:]
    b[:-1, :] |= labels[:-1, :] != labels[1:, :]
    return b


def images():
    astro = (resize(data.astronaut(), (160, 160), anti_aliasing=True) * 255).round().astype(np.uint8)
    coffee = (resize(data.coffee(), (120, 180), anti_aliasing=True) * 255).round().astype(np.uint8)
    idx = (ROOT / "data" / "test_subset" / "index.csv").read_text().splitlines()[1:]
    by_class = {}
    for line in idx:
        f, c = line.split(",")[:2]
        by_class.setdefault(c, f)
    tiles = [np.asarray(Image.open(ROOT / "data" / "test_subset" / by_class[c]).convert("RGB"))
             for c in sorted(by_class)[:6]]
    mosaic = np.concatenate([np.concatenate(tiles[:3], axis=1), np.concatenate(tiles[3:6], axis=1)], axis=0)
    return {"astronaut": astro, "coffee": coffee, "mosaic": mosaic}


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for name, img in images().items():
        Image.fromarray(img).save(OUT / f"{name}.png", optimize=True)
        img = np.asarray(Image.open(OUT / f"{name}.png"))  # what the Rust test reads
        s = slic(img, start_label=0, **PARAMS["slic"])
        f = felzenszwalb(img, **PARAMS["felzenszwalb"])
        for method, lab in (("slic", s), ("felzenszwalb", f)):
            Image.fromarray(boundaries(lab).astype(np.uint8) * 255).save(OUT / f"{name}_{method}.png", optimize=True)
            print(name, method, "segments", len(np.unique(lab)))
    (OUT / "params.json").write_text(json.dumps(PARAMS, indent=1) + "\n")


if __name__ == "__main__":
    main()
