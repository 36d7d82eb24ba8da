"""Material textures for the stand-in dataset (python/make_dataset.py).

A real RGB patch of gravel shows pebbles, of grass blades, of tiles joints: the texture is a
property of the material, and it is most of what tells two materials of the same colour
apart. Each class therefore gets a luminance texture of its own kind, with random scale,
orientation and contrast so that no two samples are alike:

    grass     scikit-image `grass` (CC0 photograph)
    gravel    scikit-image `gravel` (CC0 photograph)
    tile      scikit-image `brick` (CC0 photograph): laid units with joints, like pavers
    asphalt   procedural: fine aggregate grain with scattered light and dark stones
    sand      procedural: very fine grain, wind ripples
    soil      procedural: multi-scale clumpy noise with clods
    concrete  procedural: smooth mottling, fine grain, pores, sometimes a crack
    mulch     procedural: overlapping elongated chips of varied brightness
    slick_plate  procedural: a smooth plate (faint brushed grain, wiping streaks of an oil or
              water film) plus a broad specular sheen; the sheen is *additive* and has the
              illuminant's colour (dichromatic reflection: a film's surface reflection does not
              pass through the material), so it is returned separately from the luminance field

Every function returns a float32 [size, size] field with mean 1 (a multiplicative luminance
modulation); `make_dataset.py` scales its contrast. The procedural ones are drawn at twice
the size and box-filtered down (anti-aliasing). `--textures random` in make_dataset.py
restores the old class-independent draw (grass/gravel/brick for every class) for ablations.
"""
import numpy as np
from PIL import Image
from scipy import ndimage

PHOTO = {"grass": "grass", "gravel": "gravel", "tile": "brick"}
PROCEDURAL = ("asphalt", "sand", "soil", "concrete", "mulch", "slick_plate")


def load_photos():
    import skimage.data as sd

    out = {}
    for name in sorted(set(PHOTO.values())):
        a = getattr(sd, name)().astype(np.float32)
        out[name] = a / a.mean()
    return out


def photo_crop(rng, img, size):
    """A random crop (scale 1/2..3x, rotation, flip) of a photograph texture."""
    crop = int(rng.integers(size // 2, size * 3))
    y, x = rng.integers(0, img.shape[0] - crop), rng.integers(0, img.shape[1] - crop)
    c = img[y:y + crop, x:x + crop]
    c = np.asarray(Image.fromarray(c, mode="F").resize((size, size), Image.BILINEAR), dtype=np.float32)
    c = np.rot90(c, int(rng.integers(4)))
    if rng.random() < 0.5:
        c = c[:, ::-1]
    return c


def _noise(rng, n, sigma):
    """Gaussian noise low-passed at `sigma` px, unit std."""
    f = ndimage.gaussian_filter(rng.normal(0, 1, (n, n)), sigma, mode="wrap")
    return f / (f.std() + 1e-12)


def _disks(rng, n, count, r_lo, r_hi, field, values):
    yy, xx = np.mgrid[0:n, 0:n]
    for _ in range(count):
        cy, cx, r = rng.uniform(0, n), rng.uniform(0, n), rng.uniform(r_lo, r_hi)
        m = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
        field[m] = values(rng)
    return field


def asphalt(rng, n):
    f = 1.0 + 0.35 * _noise(rng, n, rng.uniform(0.6, 1.2))
    count = int(rng.integers(n * n // 60, n * n // 25))
    return _disks(rng, n, count, 0.8, rng.uniform(1.6, 3.0), f, lambda r: r.choice([0.45, 1.6]) * r.uniform(0.8, 1.2))


def sand(rng, n):
    f = 1.0 + 0.12 * _noise(rng, n, rng.uniform(0.5, 0.9))
    th, period = rng.uniform(0, np.pi), rng.uniform(10, 28)
    yy, xx = np.mgrid[0:n, 0:n]
    warp = 3.0 * _noise(rng, n, 8.0)
    phase = 2 * np.pi * ((xx * np.cos(th) + yy * np.sin(th)) + warp) / period
    return f + rng.uniform(0.04, 0.14) * np.sin(phase)


def soil(rng, n):
    f = sum(a * _noise(rng, n, s) for a, s in ((0.5, 12.0), (0.35, 5.0), (0.25, 2.0)))
    f = 1.0 + 0.4 * f / f.std()
    count = int(rng.integers(6, 20))
    return _disks(rng, n, count, 2.0, 7.0, f, lambda r: r.uniform(0.55, 1.4))


def concrete(rng, n):
    f = 1.0 + 0.07 * _noise(rng, n, rng.uniform(12, 24)) + 0.05 * _noise(rng, n, 0.7)
    count = int(rng.integers(n * n // 400, n * n // 120))
    f = _disks(rng, n, count, 0.6, 1.8, f, lambda r: r.uniform(0.35, 0.6))
    if rng.random() < 0.35:  # a hairline crack: a random walk
        y, x, th = rng.uniform(0, n), 0.0, rng.uniform(-0.6, 0.6)
        if rng.random() < 0.5:
            f = f.T.copy()
        while 0 <= x < n and 0 <= y < n:
            f[int(y), int(x)] = 0.35
            th += rng.normal(0, 0.25)
            x, y = x + np.cos(th), y + np.sin(th)
    return f


def mulch(rng, n):
    f = np.full((n, n), 0.5)
    yy, xx = np.mgrid[0:n, 0:n]
    for _ in range(int(rng.integers(180, 320))):
        cx, cy, th = rng.uniform(-4, n + 4), rng.uniform(-4, n + 4), rng.uniform(0, np.pi)
        length, width = rng.uniform(10, 40), rng.uniform(3, 7)
        u = (xx - cx) * np.cos(th) + (yy - cy) * np.sin(th)
        v = -(xx - cx) * np.sin(th) + (yy - cy) * np.cos(th)
        m = (np.abs(u) < length / 2) & (np.abs(v) < width / 2)
        f[m] = rng.lognormal(0.0, 0.35) * (1.0 + 0.15 * np.tanh(v[m]))  # shaded edge
    return f


def _oriented_noise(rng, n, along, across, th):
    """Unit-std noise stretched `along` px in direction th (brushed grain, streaks)."""
    f = ndimage.gaussian_filter(rng.normal(0, 1, (n, n)), (across, along), mode="wrap")
    f = ndimage.rotate(f, np.degrees(th), reshape=False, mode="wrap", order=1)
    return f / (f.std() + 1e-12)


def slick_plate(rng, n):
    """Luminance of a smooth oiled or wet plate: nearly uniform, faint brushed grain and a few
    broad wiping streaks of the film along one direction."""
    th = rng.uniform(0, np.pi)
    f = 1.0 + 0.03 * _oriented_noise(rng, n, rng.uniform(6, 14), 0.6, th)
    f += rng.uniform(0.04, 0.12) * _oriented_noise(rng, n, rng.uniform(30, 60), rng.uniform(3, 8), th + rng.normal(0, 0.2))
    return f


def plate_sheen(rng, size):
    """Additive specular sheen of the film [size, size] in units of the white reference: a broad
    highlight (the reflection of a bright sky or lamp), centre anywhere near the patch, streaked
    along the wiping direction like the film itself."""
    yy, xx = np.mgrid[0:size, 0:size] / float(size)
    cy, cx = rng.uniform(-0.3, 1.3, 2)
    w = rng.uniform(0.25, 0.8)
    g = np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * w * w))
    streak = 1.0 + 0.4 * _oriented_noise(rng, size, rng.uniform(15, 30), rng.uniform(1.5, 4), rng.uniform(0, np.pi))
    return (rng.uniform(0.05, 0.45) * g * np.clip(streak, 0, None)).astype(np.float32)


GENERATORS = {"asphalt": asphalt, "sand": sand, "soil": soil, "concrete": concrete, "mulch": mulch,
              "slick_plate": slick_plate}

# Contrast (depth of the modulation) per kind; photographs are re-scaled like before.
DEPTH = {"photo": (0.15, 0.5), "asphalt": (0.5, 0.9), "sand": (0.6, 1.0), "soil": (0.5, 0.9),
         "concrete": (0.6, 1.0), "mulch": (0.6, 1.0), "slick_plate": (0.6, 1.0)}


def material_texture(rng, cls, photos, size):
    """(mean-1 luminance field [size, size], texture name, additive specular field or None)
    for one sample of class `cls`."""
    if cls in PHOTO:
        c, name, depth = photo_crop(rng, photos[PHOTO[cls]], size), PHOTO[cls], DEPTH["photo"]
    else:
        n = 2 * size
        c = GENERATORS[cls](rng, n)
        c = c.reshape(size, 2, size, 2).mean((1, 3))
        name, depth = "procedural-" + cls, DEPTH[cls]
    field = _modulation(rng, c, depth)
    return field, name, (plate_sheen(rng, size) if cls == "slick_plate" else None)


def random_texture(rng, photos, size):
    """The class-independent draw (one of the three photographs for every class)."""
    names = ["grass", "gravel", "brick"]
    name = names[rng.integers(len(names))]
    return _modulation(rng, photo_crop(rng, photos[name], size), DEPTH["photo"]), name, None


def _modulation(rng, c, depth):
    c = np.asarray(c, dtype=np.float32)
    c = c / c.mean()
    amp = rng.uniform(*depth)
    return np.clip(1.0 + amp * (c - 1.0), 0.05, None).astype(np.float32)
