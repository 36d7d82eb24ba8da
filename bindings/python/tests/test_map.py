"""rsnet.map_image against the files `rsnet map` writes for the same frame (one library code
path, perception::pipeline::process_frame), and bad input."""

import json

import numpy as np
import pytest

import rsnet
from conftest import IMAGES, read_rgb, run_cli

TOL = 1e-6
CLASSES = ("asphalt", "grass", "sand", "soil", "tile", "slick")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A 256 × 384 frame: six test patches of different classes, each tiled 2 × 2 into a
    128-px block (room for a 64-px crop wherever a segmenter cuts), as a PNG and an array."""
    from PIL import Image

    first = {}
    for p in IMAGES:
        first.setdefault(p.name.split("_")[0], p)
    blocks = [np.tile(read_rgb(first[c]), (2, 2, 1)) for c in CLASSES]
    img = np.concatenate([np.concatenate(blocks[:3], 1), np.concatenate(blocks[3:], 1)], 0)
    path = tmp_path_factory.mktemp("scene") / "scene.png"
    Image.fromarray(img).save(path)
    return path, img


@pytest.fixture(scope="module")
def engine():
    return rsnet.Engine(backend="cpu")


def read_png(path):
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im)


def assert_equals_cli(out, d):
    """map_image's result equals what `rsnet map` wrote into folder d."""
    np.testing.assert_array_equal(out["label_ids"], read_png(d / "label_ids.png"))
    np.testing.assert_array_equal(out["segment_ids"], read_png(d / "segment_ids.png"))
    # costmap.png's top row is the map's highest y; the array's row 0 is the origin row
    np.testing.assert_array_equal(np.flipud(out["cost"]), read_png(d / "costmap.png"))
    for name in ("cost", "label", "friction", "friction_lo", "ood", "points"):
        layer = np.load(d / f"layer_{name}.npy")
        assert out[name].dtype == layer.dtype, name
        np.testing.assert_array_equal(out[name], layer, err_msg=name)  # NaN == NaN here
    doc = json.loads((d / "segments.json").read_text())
    for k in ("labels", "class_costs", "classified", "ood_outliers", "warnings", "patch_px",
              "crops_per_segment", "backend", "trained"):
        assert out[k] == doc[k], k
    assert out["ood_fraction"] == pytest.approx(doc["ood_fraction"], rel=1e-12)
    assert out["ood_threshold"] == pytest.approx(doc["ood_threshold"], rel=1e-12)
    assert out["resolution"] == pytest.approx(doc["costmap"]["resolution"], rel=1e-6)
    np.testing.assert_allclose(out["origin"], doc["costmap"]["origin"], rtol=0, atol=1e-6)
    assert out["cost"].shape == (doc["costmap"]["height"], doc["costmap"]["width"])
    spectra = np.fromfile(d / "spectra.f32", dtype="<f4").reshape(-1, 1550)
    np.testing.assert_array_equal(out["spectra"], spectra)
    assert len(out["segments"]) == len(doc["segment_results"]) == doc["segments"]
    for a, b in zip(out["segments"], doc["segment_results"]):
        for k in ("id", "mask_value", "area", "square", "crops", "skipped", "spectrum_index",
                  "label", "outlier"):
            assert a[k] == b[k], (k, a["id"])
        for k in ("friction", "friction_lo", "ood"):
            assert (a[k] is None) == (b[k] is None)
            if a[k] is not None:
                assert abs(a[k] - b[k]) <= TOL * max(1.0, abs(b[k]))
        if b["probabilities"] is not None:
            np.testing.assert_allclose(a["probabilities"], b["probabilities"], rtol=0, atol=TOL)
    if "cloud" in out:
        cloud = dict(doc["cloud"])
        cloud.pop("ply")
        assert out["cloud"].keys() == cloud.keys()
        for k, v in cloud.items():
            if k != "ground_plane":
                assert out["cloud"][k] == v, k
        np.testing.assert_allclose(out["cloud"]["ground_plane"]["normal"], cloud["ground_plane"]["normal"], atol=1e-9)
    else:
        assert doc["cloud"] is None


def test_defaults_equal_cli(scene, engine, tmp_path):
    """`rsnet map IMAGE` with every default (SLIC, colour merging, 32 segments, 4 crops,
    top-down at 0.05 m) and map_image(IMAGE) with every default: the same frame."""
    path, img = scene
    run_cli("map", path, "--backend", "cpu", "-o", tmp_path)
    out = rsnet.map_image(path, engine=engine)
    assert out["label_ids"].shape == img.shape[:2] and out["cost"].shape == img.shape[:2]
    assert out["classified"] >= 3 and out["backend"] == "cpu" and out["trained"] is True
    assert_equals_cli(out, tmp_path)
    # the classified pixels carry their segment's values in the top-down grid (row 0 = bottom)
    s = next(s for s in out["segments"] if s["label"] is not None)
    ys, xs = np.nonzero(out["segment_ids"] == s["id"])
    assert np.all(np.flipud(out["label"])[ys, xs] == s["label"])
    assert np.all(np.flipud(out["friction"])[ys, xs] == np.float32(s["friction"]))
    # a pinhole camera onto the default ground grid (8 m ahead, 4 m each side, 5 cm)
    cam = (250.0, 250.0, img.shape[1] / 2, img.shape[0] / 3, 1.2, 20.0)
    run_cli("map", path, "--camera", ",".join(map(str, cam)), "--backend", "cpu", "-o", tmp_path / "cam")
    out = rsnet.map_image(path, camera=cam, engine=engine)
    assert out["cost"].shape == (160, 160)
    assert_equals_cli(out, tmp_path / "cam")


def test_grid_costs_and_an_array_equal_cli(scene, engine, tmp_path):
    path, img = scene
    run_cli("map", path, "--segmenter", "grid", "--cell", 96, "--costs", "sand=200,tile=30",
            "--resolution", 0.1, "--batch", 5, "--backend", "cpu", "-o", tmp_path)
    out = rsnet.map_image(img, segmenter="grid", cell=96, costs={"sand": 200, "tile": 30},
                          resolution=0.1, batch=5, engine=engine)
    assert_equals_cli(out, tmp_path)
    assert out["class_costs"][out["labels"].index("sand")] == 200


def test_felzenszwalb_equals_cli(scene, engine, tmp_path):
    path, _ = scene
    run_cli("map", path, "--segmenter", "felzenszwalb", "--fh-scale", 200, "--max-segments", 12,
            "--crops", 2, "--merge-delta-e", 6, "--backend", "cpu", "-o", tmp_path)
    out = rsnet.map_image(path, segmenter="felzenszwalb", fh_scale=200, max_segments=12,
                          crops=2, merge_delta_e=6, engine=engine)
    assert_equals_cli(out, tmp_path)
    assert len(out["segments"]) <= 12


def write_ply(path, pts):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(pts)}", "property float x",
             "property float y", "property float z", "end_header"]
    # each float32 by the shortest repr of its exact value: read back as f32 (Rust) or as
    # f64 then cast (numpy), it is the same float32
    lines += [" ".join(repr(float(v)) for v in p) for p in pts]
    path.write_text("\n".join(lines) + "\n")


def test_masks_camera_and_cloud_equal_cli(scene, engine, tmp_path):
    from PIL import Image

    path, img = scene
    h, w = img.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    mask[:, 128:] = 7
    mask[140:, :200] = 9
    mask[:20, :20] = 3  # a sliver too small for one 64-px crop: stays unclassified
    mask[40:50, 300:] = 0  # background pixels inside a segment
    Image.fromarray(mask).save(tmp_path / "mask.png")
    # flat ground 1-6 m ahead and a 0.5 m box standing on it
    rng = np.random.default_rng(3)
    ground = np.c_[rng.uniform(1, 6, 3000), rng.uniform(-2, 2, 3000), rng.normal(0, 0.01, 3000)]
    box = np.c_[rng.uniform(3, 3.4, 300), rng.uniform(-0.2, 0.2, 300), rng.uniform(0.1, 0.5, 300)]
    pts = np.vstack([ground, box]).astype(np.float32)
    write_ply(tmp_path / "cloud.ply", pts)
    cam = (250.0, 250.0, w / 2, h / 3, 1.2, 20.0)
    run_cli("map", path, "--segments", tmp_path / "mask.png", "--background", 0,
            "--outliers", "class", "--camera", ",".join(map(str, cam)), "--ground", "0.5,7,-3,3,0.1",
            "--points", tmp_path / "cloud.ply", "--backend", "cpu", "-o", tmp_path / "o")
    for segments, points in [(tmp_path / "mask.png", tmp_path / "cloud.ply"),
                             (mask, np.loadtxt(tmp_path / "cloud.ply", skiprows=7)),
                             (mask.astype(np.int64), pts)]:
        out = rsnet.map_image(path, camera=cam, ground=(0.5, 7, -3, 3, 0.1), segments=segments,
                              background=0, outliers="class", points=points, engine=engine)
        assert_equals_cli(out, tmp_path / "o")
    assert any(s["square"] is not None and not s["crops"] for s in out["segments"])
    assert out["cloud"]["obstacle"] > 0 and out["cloud"]["ground"] > 0
    assert (out["cost"] == 254).any() and out["points"].sum() > 0


def test_default_engine_and_the_planner_take_the_cost_grid(scene):
    path, _ = scene
    out = rsnet.map_image(path, segmenter="grid", cell=128)
    p = rsnet.Planner(out["cost"], resolution=out["resolution"], origin=out["origin"],
                      config={"samples": 64, "horizon": 20}, backend="cpu")
    plan = p.plan((0.5, 3.0, 0.0), (15.0, 3.0))
    assert plan["trajectory"].shape == (21, 3)


def test_bad_map_input_raises(scene, engine, tmp_path):
    path, img = scene
    bad = [
        (dict(camera=(1, 2, 3)), "camera must be 6 numbers"),
        (dict(camera=(0, 100, 1, 1, 1, 10)), "focal lengths"),
        (dict(camera=(100, 100, 1, 1, 1, 10), ground=(1, 2)), "ground must be"),
        (dict(camera=(100, 100, 1, 1, 1, 10), ground=(1, 2, 0)), "resolution > 0"),
        (dict(resolution=-1.0), "resolution must be"),
        (dict(costs={"lava": 3}), "not a class of these weights"),
        (dict(costs={"sand": 300}), "0..=255"),
        (dict(outliers="drop"), "outliers must be"),
        (dict(segmenter="watershed"), "segmenter must be"),
        (dict(segmenter="mask"), "needs segments"),
        (dict(segmenter="slic", segments=np.zeros(img.shape[:2], np.uint8)), "drop one of them"),
        (dict(segments=np.zeros((10, 10), np.uint8)), "mask is 10×10"),
        (dict(segments=np.zeros(img.shape[:2], np.uint8), background=0), "no segments"),
        (dict(segments=np.zeros(img.shape[:2], np.float32)), "integer array"),
        (dict(segments=np.full(img.shape[:2], -1, np.int32)), "0..=4294967295"),
        (dict(points=np.zeros((5, 3), np.float32)), "need a camera"),
        (dict(camera=(100, 100, 1, 1, 1, 10), points=np.zeros((5, 2))), "(N, 3)"),
        (dict(crops=0), "crops must be at least 1"),
        (dict(segmenter="grid", cell=16), "smaller than one 64 px crop"),
    ]
    for kw, message in bad:
        with pytest.raises(ValueError) as e:
            rsnet.map_image(img, engine=engine, **kw)
        assert message in str(e.value), (kw, str(e.value))
    with pytest.raises(ValueError, match="uint8"):
        rsnet.map_image(img.astype(np.float32), engine=engine)
    with pytest.raises(FileNotFoundError, match="missing.png"):
        rsnet.map_image(path.parent / "missing.png", engine=engine)
