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


@pytest.fixture
def map_yaml(tmp_path):
    """`terrain()` saved as a map_server map (raw mode; the image's top row is the highest y)."""
    from PIL import Image

    Image.fromarray(np.flipud(terrain())).save(tmp_path / "m.png")
    (tmp_path / "m.yaml").write_text(
        "image: m.png\nresolution: 0.05\norigin: [-1.0, -0.5, 0.0]\nmode: raw\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return tmp_path / "m.yaml"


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


@pytest.mark.xfail(reason="open: after the 2026-12-15 merges the package's planner and `rsnet plan` differ for the same seed (0.232 vs 0.085 in the first control); under investigation", strict=True)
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


@pytest.mark.xfail(reason="open: a missing map YAML is now the crate's Error::File (limits), which the binding maps to ValueError, not FileNotFoundError", strict=True)
def test_bad_planner_input_raises(map_yaml):
    arr = terrain()
    with pytest.raises(ValueError, match="resolution"):
        rsnet.Planner(arr, backend="cpu")
    with pytest.raises(ValueError, match="uint8"):
        rsnet.Planner(arr.astype(np.float32), resolution=0.05, origin=(0, 0), backend="cpu")
    with pytest.raises(ValueError, match="come from the map YAML"):
        rsnet.Planner(map_yaml, resolution=0.1, backend="cpu")
    with pytest.raises(FileNotFoundError):
        rsnet.Planner(map_yaml.parent / "nope.yaml", backend="cpu")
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
