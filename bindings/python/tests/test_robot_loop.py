"""rsnet.RobotLoop: the crate's frame -> control loop, against the same frame through
rsnet.map_image and rsnet.Planner (the loop's host path is those two, in the library), and
bad input."""

import numpy as np
import pytest

import rsnet
from conftest import REPO

SAMPLE = REPO / "assets" / "sample"
MAP = dict(segmenter="grid", cell=64)
PLANNER = {"samples": 256, "horizon": 40}


@pytest.fixture(scope="module")
def frame():
    from PIL import Image

    with Image.open(SAMPLE / "frame.png") as im:
        return np.asarray(im.convert("RGB"))


def test_a_frame_gives_the_control_map_image_and_the_planner_give(frame):
    h, w = frame.shape[:2]
    loop = rsnet.RobotLoop(SAMPLE / "camera.yaml", (w, h), ground=(8, 3, 0.05), options=MAP,
                           planner=PLANNER, backend="cpu")
    assert loop.backend == "cpu"
    out = loop.step(frame, (0.0, 0.0, 0.0), (6.0, 0.0))
    m = rsnet.map_image(frame, camera=SAMPLE / "camera.yaml", ground=(8, 3, 0.05),
                        engine=rsnet.Engine(backend="cpu"), **MAP)
    p = rsnet.Planner(m["cost"], resolution=m["resolution"], origin=m["origin"],
                      config=PLANNER, backend="cpu")
    want = p.plan((0.0, 0.0, 0.0), (6.0, 0.0))
    # one library path: the same grid, the same planner, the same first cycle
    np.testing.assert_array_equal(out["control"], want["control"])
    np.testing.assert_array_equal(out["trajectory"], want["trajectory"])
    assert out["reached_goal"] == want["reached_goal"]
    assert out["trajectory"].shape == (PLANNER["horizon"] + 1, 3)
    assert out["control"][0] > 0, "the goal is straight ahead: drive forward"
    assert out["backend"] == "cpu" and out["note"] is None
    assert out["ms"]["total"] >= out["ms"]["segment"] > 0


def test_bad_loop_input_raises(frame):
    h, w = frame.shape[:2]
    cam = SAMPLE / "camera.yaml"
    with pytest.raises(ValueError, match="unknown field `crop`"):
        rsnet.RobotLoop(cam, (w, h), options={"crop": 2})
    with pytest.raises(ValueError, match="own argument"):
        rsnet.RobotLoop(cam, (w, h), options={"camera": "x.yaml"})
    with pytest.raises(ValueError, match="crops must be at least 1"):
        rsnet.RobotLoop(cam, (w, h), options={"crops": 0})
    with pytest.raises(ValueError, match="calibrated for"):
        rsnet.RobotLoop(cam, (w + 1, h), options=MAP, backend="cpu")
    loop = rsnet.RobotLoop(cam, (w, h), ground=(8, 3, 0.05), options=MAP, planner=PLANNER,
                           backend="cpu")
    with pytest.raises(ValueError, match="this loop is for"):
        loop.step(frame[:, :-1].copy(), (0, 0, 0), (6, 0))
    with pytest.raises(ValueError, match="goal"):
        loop.step(frame, (0, 0, 0), (6,))
