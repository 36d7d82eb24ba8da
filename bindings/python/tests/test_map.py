"""rsnet.map_image against `rsnet map`'s files (same library code path), and bad input."""

import json

import numpy as np
import pytest

import rsnet
from conftest import IMAGES, read_rgb, run_cli

TOL = 1e-6


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A 128 × 192 image tiled from six test patches of different classes, as a PNG."""
    from PIL import Image

    pick = [p for p in IMAGES if p.name.split("_")[0] in ("asphalt", "grass", "sand", "soil", "tile")]
    by_class = {}
    for p in pick:
        by_class.setdefault(p.name.split("_")[0], p)
    tiles = [read_rgb(p) for p in list(by_class.values())] + [read_rgb(IMAGES[-1])]
    img = np.concatenate([np.concatenate(tiles[:3], 1), np.concatenate(tiles[3:6], 1)], 0)
    path = tmp_path_factory.mktemp("scene") / "scene.png"
    Image.fromarray(img).save(path)
    return path, img


def read_png(path):
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im)


def assert_equals_cli(out, d):
    """map_image's result equals what `rsnet map` wrote into directory d."""
    np.testing.assert_array_equal(out["label_ids"], read_png(d / "label_ids.png"))
    np.testing.assert_array_equal(out["segment_ids"], read_png(d / "segment_ids.png"))
    # costmap.png's top row is the map's highest y; the array's row 0 is the origin row
    np.testing.assert_array_equal(np.flipud(out["cost"]), read_png(d / "costmap.png"))
    doc = json.loads((d / "segments.json").read_text())
    assert out["labels"] == doc["labels"] and out["class_costs"] == doc["class_costs"]
    assert out["cost_resolution"] == pytest.approx(doc["costmap"]["resolution"])
    np.testing.assert_allclose(out["cost_origin"], doc["costmap"]["origin"], atol=1e-6)
    assert out["ood_threshold"] == pytest.approx(doc["ood_threshold"], rel=1e-12)
    spectra = np.fromfile(d / "spectra.f32", dtype="<f4").reshape(-1, 1550)
    np.testing.assert_allclose(out["spectra"], spectra, rtol=0, atol=TOL)
    assert len(out["segments"]) == len(doc["segment_results"])
    for a, b in zip(out["segments"], doc["segment_results"]):
        assert (a["id"], a["mask_value"], a["area"], a["square"], a["label"], a["outlier"]) == (
            b["id"], b["mask_value"], b["area"], b["square"], b["label"], b["outlier"])
        for k in ("friction", "ood"):
            assert (a[k] is None) == (b[k] is None)
            if a[k] is not None:
                assert abs(a[k] - b[k]) <= TOL * max(1.0, abs(b[k]))
        if b["probabilities"] is not None:
            np.testing.assert_allclose(a["probabilities"], b["probabilities"], rtol=0, atol=TOL)
    # the per-pixel float layers follow the segments
    seg = out["segment_ids"]
    for s in out["segments"]:
        where = seg == s["id"]
        if s["square"] is None:
            assert np.all(np.isnan(out["friction"][where]))
        else:
            # the JSON holds the f32 values' shortest decimal form: back to f32 they are exact
            assert np.all(out["friction"][where] == np.float32(s["friction"]))
            assert np.all(out["ood"][where] == np.float32(s["ood"]))
            assert np.all(out["outlier"][where] == s["outlier"])


@pytest.fixture(scope="module")
def engine():
    return rsnet.Engine(backend="cpu")


def test_grid_top_down_equals_cli(scene, engine, tmp_path):
    path, img = scene
    run_cli("map", path, "--cell", 32, "--backend", "cpu", "-o", tmp_path, "--costs", "sand=200")
    for image in (path, img):  # a path reads the file as the CLI does; an array is the same pixels
        out = rsnet.map_image(image, cell=32, costs={"sand": 200}, engine=engine)
        assert out["label_ids"].shape == img.shape[:2] and out["cost"].shape == img.shape[:2]
        assert out["backend"] == "cpu" and out["trained"] is True
        assert_equals_cli(out, tmp_path)


def test_mask_and_camera_equal_cli(scene, engine, tmp_path):
    from PIL import Image

    path, img = scene
    mask = np.zeros(img.shape[:2], np.uint8)
    mask[:, 64:] = 7
    mask[90:, :100] = 9
    mask[:20, :20] = 3  # a sliver whose largest square is under min_side 24 stays unclassified
    mask[40:50, 150:] = 0  # background pixels inside a segment
    Image.fromarray(mask).save(tmp_path / "mask.png")
    cam = ["--camera", "120,120,96,20,1.2,35", "--ground", "5,3,0.05"]
    run_cli("map", path, "--segments", tmp_path / "mask.png", "--background", 0,
            "--min-side", 24, "--outliers", "class", *cam, "--backend", "cpu", "-o", tmp_path / "o")
    for segments in (tmp_path / "mask.png", mask, mask.astype(np.int64)):
        out = rsnet.map_image(path, camera=(120, 120, 96, 20, 1.2, 35), ground=(5, 3, 0.05),
                              segments=segments, background=0, min_side=24, outliers="class",
                              engine=engine)
        assert_equals_cli(out, tmp_path / "o")
    assert any(s["square"] is None for s in out["segments"])


def test_default_engine_and_planner_take_the_cost_grid(scene):
    path, _ = scene
    out = rsnet.map_image(path, cell=64)
    p = rsnet.Planner(out["cost"], resolution=out["cost_resolution"], origin=out["cost_origin"],
                      config={"samples": 64, "horizon": 20}, backend="cpu")
    plan = p.plan((0.2, 3.0, 0.0), (9.0, 3.0))
    assert plan["trajectory"].shape == (21, 3)


def test_bad_map_input_raises(scene, engine):
    path, img = scene
    with pytest.raises(ValueError, match="camera must be 6 numbers"):
        rsnet.map_image(img, camera=(1, 2, 3), engine=engine)
    with pytest.raises(ValueError, match="camera: focal lengths"):
        rsnet.map_image(img, camera=(0, 100, 1, 1, 1, 10), engine=engine)
    with pytest.raises(ValueError, match="resolution must be"):
        rsnet.map_image(img, resolution=-1.0, engine=engine)
    with pytest.raises(ValueError, match='not a class of these weights'):
        rsnet.map_image(img, costs={"lava": 3}, engine=engine)
    with pytest.raises(ValueError, match="0..=255"):
        rsnet.map_image(img, costs={"sand": 300}, engine=engine)
    with pytest.raises(ValueError, match="outliers must be"):
        rsnet.map_image(img, outliers="drop", engine=engine)
    with pytest.raises(ValueError, match="mask is 10×10"):
        rsnet.map_image(img, segments=np.zeros((10, 10), np.uint8), engine=engine)
    with pytest.raises(ValueError, match="no segments"):
        rsnet.map_image(img, segments=np.zeros(img.shape[:2], np.uint8), background=0, engine=engine)
    with pytest.raises(ValueError, match="integer array"):
        rsnet.map_image(img, segments=np.zeros(img.shape[:2], np.float32), engine=engine)
    with pytest.raises(ValueError, match="uint8"):
        rsnet.map_image(img.astype(np.float32), engine=engine)
    with pytest.raises(FileNotFoundError):
        rsnet.map_image(path.parent / "missing.png", engine=engine)
