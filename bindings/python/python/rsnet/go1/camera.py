"""The camera in the loop: ground geoms textured with class images, the trunk camera
rendered offscreen (``MUJOCO_GL=osmesa`` without a GPU, ``egl`` with one), each frame through
``rsnet.map_image`` (``rsnet map``'s frame path: segmenter, crops, network, fusion, ground
projection with this camera's height and pitch), and the friction of the ground ahead
remembered along the track so the feet can be given the μ̂ of ground they stand on after
the camera has passed it.

The μ the MPC gets is the minimum μ̂ (or μ_lo) over the remembered cells from just behind
the rearmost foot to ``view_ahead`` metres ahead of the CoM (the paper's rule: the minimum
over the patches in view).
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
from typing import Dict, List, Optional

import numpy as np

import mujoco

from .sim import MODEL_PATH

TILE_M = 0.2  # one 64 px patch image covers 0.2 m x 0.2 m of ground


def mosaic(data_dir: str, cls: str, path: str, rng: np.random.Generator, n: int = 4) -> str:
    """An n x n mosaic of random patch images of `cls` (data_dir/index.csv), saved as PNG."""
    from PIL import Image

    rows = [r for r in csv.DictReader(open(os.path.join(data_dir, "index.csv"))) if r["class"] == cls]
    if not rows:
        raise ValueError(f"no images of class {cls!r} in {data_dir}")
    tiles = []
    for _ in range(n * n):
        f = rows[rng.integers(len(rows))]["file"]
        with Image.open(os.path.join(data_dir, f)) as im:
            tiles.append(np.asarray(im.convert("RGB").resize((64, 64))))
    img = np.vstack([np.hstack(tiles[i * n:(i + 1) * n]) for i in range(n)])
    Image.fromarray(img).save(path)
    return path


def textured_model(task, data_dir: str, rng: np.random.Generator, workdir: Optional[str] = None):
    """`task`'s model with every ground geom textured by a mosaic of its class's images
    (Region.name is the class)."""
    workdir = workdir or tempfile.mkdtemp(prefix="rsnet_go1_tex_")
    spec = mujoco.MjSpec.from_file(MODEL_PATH)
    n = 4
    for i, reg in enumerate(task.regions):
        path = mosaic(data_dir, reg.name, os.path.join(workdir, f"r{i}_{reg.name}.png"), rng, n)
        spec.add_texture(name=f"tex{i}", type=mujoco.mjtTexture.mjTEXTURE_2D, file=path)
        mat = spec.add_material(name=f"mat{i}")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"tex{i}"
        mat.texrepeat = [1.0 / (n * TILE_M), 1.0 / (n * TILE_M)]
        mat.texuniform = True
    floor = spec.geom("floor")
    floor.friction = [task.regions[0].mu, 0.005, 0.0001]
    floor.material = "mat0"
    for i, reg in enumerate(task.regions[1:], start=1):
        spec.worldbody.add_geom(
            name=f"{reg.name}{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(reg.x1 - reg.x0) / 2, 2.0, 0.0005], pos=[(reg.x0 + reg.x1) / 2, 0.0, 0.0005],
            friction=[reg.mu, 0.005, 0.0001], priority=1, contype=1, conaffinity=1, condim=3,
            material=f"mat{i}")
    return spec.compile()


class CameraEstimator:
    """Renders the trunk camera every 1/hz s of simulated time, maps the frame and
    remembers μ̂ and μ_lo per 5 cm of track (x), the latest frame's value winning.

    640 x 480: at 320 x 240 the plate's tiles 0.5 m ahead were too thin in the image for
    the map step's square crops, and the plate was only classified 0.3 m ahead of the
    camera (measured on the track: 0.2 m before the front feet reached it)."""

    def __init__(self, model, engine=None, hz: float = 2.0, width: int = 640, height: int = 480,
                 bin_m: float = 0.05, half_width: float = 0.3, view_ahead: float = 1.0):
        from .. import Engine

        self.m = model
        self.renderer = mujoco.Renderer(model, height, width)
        self.cam = model.camera("ground_cam").id
        fovy = model.cam_fovy[self.cam]
        self.f = (height / 2) / math.tan(math.radians(fovy) / 2)
        self.w, self.h = width, height
        self.engine = engine or Engine(backend="cpu")
        self.period = 1.0 / hz
        self.next_t = 0.0
        self.bin = bin_m
        self.half_width = half_width
        self.view_ahead = view_ahead
        self.mu: Dict[int, float] = {}
        self.mu_lo: Dict[int, float] = {}
        self.frames = 0
        self.map_s = 0.0
        self.render_s = 0.0

    def close(self):
        self.renderer.close()

    def update(self, d, t: float):
        if t + 1e-9 < self.next_t:
            return
        import time

        from .. import map_image

        self.next_t = t + self.period
        t0 = time.perf_counter()
        self.renderer.update_scene(d, camera=self.cam)
        frame = self.renderer.render().copy()
        t1 = time.perf_counter()
        pos = d.cam_xpos[self.cam]
        rot = d.cam_xmat[self.cam].reshape(3, 3)
        fwd = -rot[:, 2]
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, -fwd[2]))))
        yaw = math.atan2(fwd[1], fwd[0])
        out = map_image(frame, camera=(self.f, self.f, self.w / 2, self.h / 2, float(pos[2]), pitch),
                        ground=(self.view_ahead + 0.5, self.half_width, self.bin), engine=self.engine)
        self.map_s += time.perf_counter() - t1
        self.render_s += t1 - t0
        self.frames += 1
        res = out["resolution"]
        ox, oy = out["origin"]
        f, flo = out["friction"], out["friction_lo"]
        rows, cols = f.shape
        c, s = math.cos(yaw), math.sin(yaw)
        best: Dict[int, float] = {}
        best_lo: Dict[int, float] = {}
        for j in range(cols):
            gx = ox + (j + 0.5) * res
            col = f[:, j]
            ok = np.isfinite(col)
            if not ok.any():
                continue
            i = int(np.flatnonzero(ok)[np.argmin(col[ok])])
            gy = oy + (i + 0.5) * res
            wx = pos[0] + c * gx - s * gy
            b = int(math.floor(wx / self.bin))
            best[b] = min(best.get(b, math.inf), float(col[ok].min()))
            lo = flo[:, j]
            lo_ok = np.isfinite(lo)
            if lo_ok.any():
                best_lo[b] = min(best_lo.get(b, math.inf), float(lo[lo_ok].min()))
        self.mu.update(best)
        self.mu_lo.update(best_lo)

    def estimate(self, x_from: float, x_to: float, lo: bool = False) -> Optional[float]:
        table = self.mu_lo if lo else self.mu
        b0, b1 = int(math.floor(x_from / self.bin)), int(math.floor(x_to / self.bin))
        vals = [table[b] for b in range(b0, b1 + 1) if b in table]
        if not vals:
            vals = list(table.values())
        return min(vals) if vals else None
