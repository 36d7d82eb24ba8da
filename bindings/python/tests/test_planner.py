"""rsnet.Planner against `rsnet plan` for a seed, the array and YAML forms, bad input."""

import json

import numpy as np
import pytest

import rsnet
from conftest import run_cli

TOL = 1e-6


def terrain(h=60, w=80):
    """A 4 × 3 m map at 5 cm: free, a band of cost 200 across the middle, a lethal block."""
    c = np.zeros((h, w), np.uint8)
    c[:, 30:45] = 200
    c[10:20, 55:65] = 254
    return c


def save_map(tmp_path, cells, mode, name="m"):
    """`cells` (row 0 = the origin row) saved as a map YAML and its PNG, whose top row is
    the highest y as in map_server."""
    from PIL import Image

    Image.fromarray(np.flipud(cells)).save(tmp_path / f"{name}.png")
    (tmp_path / f"{name}.yaml").write_text(
        f"image: {name}.png\nresolution: 0.05\norigin: [-1.0, -0.5, 0.0]\nmode: {mode}\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return tmp_path / f"{name}.yaml"


@pytest.fixture
def map_yaml(tmp_path):
    """`terrain()` as a map file in rsnet's lossless `costmap_2d` mode (the pixel is the
    cost byte), so the YAML and the array forms hold the same cells."""
    return save_map(tmp_path, terrain(), "costmap_2d")


def cli_plan(map_yaml, iters, extra=()):
    out = run_cli(
        "plan", "--map", map_yaml, "--start", "-0.8,0.9,0.3", "--goal", "2.7,1.2",
        "--backend", "cpu", "--iters", iters, "--samples", 256, "--horizon", 40, "--seed", 5,
        *extra,
    )
    return json.loads(out.strip().splitlines()[-1])


def assert_plan_equal(py, cli):
    np.testing.assert_allclose(py["control"], [cli["control"]["v"], cli["control"]["w"]], rtol=0, atol=TOL)
    np.testing.assert_allclose(py["controls"], [[c["v"], c["w"]] for c in cli["controls"]], rtol=0, atol=TOL)
    np.testing.assert_allclose(
        py["trajectory"], [[s["x"], s["y"], s["theta"]] for s in cli["trajectory"]], rtol=0, atol=TOL
    )
    assert py["min_cost"] == pytest.approx(cli["min_cost"], rel=1e-6, abs=TOL)


@pytest.mark.parametrize("variant", ["smooth", "vanilla"])
def test_planner_equals_the_cli_for_a_seed(map_yaml, variant):
    cli = cli_plan(map_yaml, 6, ["--vanilla"] if variant == "vanilla" else [])
    assert cli["variant"] == {"smooth": "smppi", "vanilla": "mppi"}[variant]
    cfg = dict(samples=256, horizon=40, seed=5, shift=False, best_trajectory=True, variant=variant)
    for costmap, kw in [(map_yaml, {}), (terrain(), dict(resolution=0.05, origin=(-1.0, -0.5)))]:
        p = rsnet.Planner(costmap, config=cfg, backend="cpu", **kw)
        for _ in range(6):
            out = p.plan((-0.8, 0.9, 0.3), (2.7, 1.2))
        assert out["controls"].shape == (40, 2) and out["trajectory"].shape == (41, 3)
        assert out["best_trajectory"].shape == (41, 3)
        assert out["cycle"] == 5
        assert_plan_equal(out, cli)


def test_reset_restarts_and_set_costmap_changes_the_plan(map_yaml):
    cfg = dict(samples=128, horizon=30, seed=1)
    p = rsnet.Planner(map_yaml, config=cfg, backend="cpu")
    first = p.plan([-0.8, 0.9, 0.3], np.array([2.7, 1.2]))
    second = p.plan([-0.8, 0.9, 0.3], [2.7, 1.2])
    assert second["cycle"] == 1
    p.reset()
    again = p.plan([-0.8, 0.9, 0.3], [2.7, 1.2])
    np.testing.assert_array_equal(again["controls"], first["controls"])
    assert again["cycle"] == 0
    # a lethal wall from x = 0 on: the first plan crossed it, the new one stops short
    assert first["trajectory"][:, 0].max() > 0.05
    wall = terrain()
    wall[:, 20:] = 254
    p.reset()
    p.set_costmap(wall, resolution=0.05, origin=(-1.0, -0.5))
    blocked = p.plan([-0.8, 0.9, 0.3], [2.7, 1.2])
    assert blocked["trajectory"][:, 0].max() < 0.0
    assert p.config["samples"] == 128 and p.config["variant"] == "Smooth"


def test_raw_mode_maps_read_as_map_server_reads_them(tmp_path):
    """`mode: raw` is map_server's: the pixel is an OccupancyGrid value (0..100, anything
    else unknown), turned into a cost as costmap_2d's static layer does (floor(v / 100 *
    254), 100 lethal, unknown 255). Not the cost byte: a raw map of terrain() is another
    map, and plans differently (what once made the package and `rsnet plan` look apart)."""
    occ = np.zeros((60, 80), np.uint8)
    occ[:, 30:45] = 50
    occ[10:20, 55:65] = 100
    occ[40:50, 5:15] = 200  # not an occupancy value: unknown
    costs = np.where(occ <= 100, occ.astype(np.int64) * 254 // 100, 255).astype(np.uint8)
    assert costs[0, 30] == 127 and costs[10, 55] == 254 and costs[40, 5] == 255
    cfg = dict(samples=128, horizon=30, seed=3, shift=False)
    from_raw = rsnet.Planner(save_map(tmp_path, occ, "raw", "r"), config=cfg, backend="cpu")
    from_cells = rsnet.Planner(costs, resolution=0.05, origin=(-1.0, -0.5), config=cfg, backend="cpu")
    a = [from_raw.plan((-0.8, 0.9, 0.3), (2.7, 1.2)) for _ in range(3)][-1]
    b = [from_cells.plan((-0.8, 0.9, 0.3), (2.7, 1.2)) for _ in range(3)][-1]
    np.testing.assert_array_equal(a["controls"], b["controls"])
    # terrain() read as raw is not terrain(): its 200 and 254 cells are unknown there
    other = rsnet.Planner(save_map(tmp_path, terrain(), "raw", "t"), config=cfg, backend="cpu")
    same = rsnet.Planner(terrain(), resolution=0.05, origin=(-1.0, -0.5), config=cfg, backend="cpu")
    c = [other.plan((-0.8, 0.9, 0.3), (2.7, 1.2)) for _ in range(3)][-1]
    d = [same.plan((-0.8, 0.9, 0.3), (2.7, 1.2)) for _ in range(3)][-1]
    assert np.abs(c["controls"] - d["controls"]).max() > 1e-3


def test_default_config_is_the_librarys(map_yaml):
    """No config: PlannerConfig::default() (the paper's setting, a control loop's warm
    start); config={"variant": "vanilla"}: PlannerConfig::vanilla(), as `rsnet plan --vanilla`."""
    smooth = rsnet.Planner(map_yaml, backend="cpu").config
    assert (smooth["samples"], smooth["horizon"], smooth["dt"], smooth["variant"]) == (1024, 100, pytest.approx(0.05), "Smooth")
    assert smooth["shift"] is True and smooth["best_trajectory"] is False and smooth["seed"] == 0
    vanilla = rsnet.Planner(map_yaml, config={"variant": "vanilla"}, backend="cpu").config
    assert vanilla["variant"] == "Vanilla" and vanilla["w_smooth"] == 0.0
    assert vanilla["sigma_v"] == pytest.approx(0.8) and vanilla["sigma_w"] == pytest.approx(1.0)
    assert {k: v for k, v in vanilla.items() if k not in ("variant", "sigma_v", "sigma_w", "w_smooth")} == {
        k: v for k, v in smooth.items() if k not in ("variant", "sigma_v", "sigma_w", "w_smooth")}


def test_bad_planner_input_raises(map_yaml):
    arr = terrain()
    with pytest.raises(ValueError, match="resolution"):
        rsnet.Planner(arr, backend="cpu")
    with pytest.raises(ValueError, match="uint8"):
        rsnet.Planner(arr.astype(np.float32), resolution=0.05, origin=(0, 0), backend="cpu")
    with pytest.raises(ValueError, match="come from the map YAML"):
        rsnet.Planner(map_yaml, resolution=0.1, backend="cpu")
    with pytest.raises(FileNotFoundError, match="map YAML .*nope.yaml: does not exist"):
        rsnet.Planner(map_yaml.parent / "nope.yaml", backend="cpu")
    with pytest.raises(ValueError, match="is an image"):
        rsnet.Planner(map_yaml.with_suffix(".png"), backend="cpu")
    with pytest.raises(ValueError, match="variant must be"):
        rsnet.Planner(map_yaml, config={"variant": "fancy"}, backend="cpu")
    with pytest.raises(ValueError, match="no field \"samplez\""):
        rsnet.Planner(map_yaml, config={"samplez": 3}, backend="cpu")
    with pytest.raises(ValueError, match="samples must be at least 1"):
        rsnet.Planner(map_yaml, config={"samples": 0}, backend="cpu")
    with pytest.raises(ValueError, match="dt must be finite"):
        rsnet.Planner(map_yaml, config={"dt": -1.0}, backend="cpu")
    with pytest.raises(ValueError, match="config"):
        rsnet.Planner(map_yaml, config={"horizon": "long"}, backend="cpu")
    with pytest.raises(ValueError, match="backend must be"):
        rsnet.Planner(map_yaml, backend="fpga")
    p = rsnet.Planner(map_yaml, config={"samples": 16, "horizon": 8}, backend="cpu")
    with pytest.raises(ValueError, match="outside the map"):
        p.plan((50.0, 0.0, 0.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="goal must be finite"):
        p.plan((0.0, 0.0, 0.0), (float("nan"), 1.0))
    with pytest.raises(ValueError, match="3 numbers"):
        p.plan((0.0, 0.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="cost map resolution"):
        p.set_costmap(arr, resolution=0.0, origin=(0.0, 0.0))


def test_the_plan_says_whether_it_reaches_the_goal_and_which_sequence_it_is(map_yaml):
    cfg = dict(samples=256, horizon=40, seed=5, shift=False, v_min=0.0, goal_tolerance=0.3)
    p = rsnet.Planner(map_yaml, config=cfg, backend="cpu")
    assert p.config["v_min"] == 0.0 and p.config["goal_yaw"] is None
    for _ in range(10):
        out = p.plan((-0.8, 0.9, 0.3), (2.7, 1.2))
    end = out["trajectory"][-1]
    d = float(np.hypot(end[0] - 2.7, end[1] - 1.2))
    assert out["distance_to_goal_m"] == pytest.approx(d, abs=1e-5)
    assert out["reached_goal"] == (d <= 0.3)
    assert out["plan_source"] in ("weighted_mean", "best_sample")
    assert out["plan_cost"] <= out["min_cost"] * (1 + 2e-4) + 1e-3
    assert (out["controls"][:, 0] >= 0.0).all(), "v_min 0 forbids reversing"
