"""rsnet.QuadrupedMpc, and the articulated Go1 it walks in MuJoCo (rsnet.go1): stands and
trots on asphalt-like ground within the motors' torque limits, every solved force inside
its cone; on a slick plate a fixed μ = 0.5 slips and falls where the oracle walks; a short
Monte Carlo. The MuJoCo tests need the `mujoco` wheel (pip install mujoco==3.17.0)."""

import math
import os

import numpy as np
import pytest

import rsnet
from conftest import SUBSET

FEET = np.array([[0.1881, -0.1268, -0.32], [0.1881, 0.1268, -0.32],
                 [-0.1881, -0.1268, -0.32], [-0.1881, 0.1268, -0.32]])
TOL_N = 1e-4  # solver tolerance on |f_t| - mu f_z, N


def test_mpc_forces_lie_in_each_feet_own_cone():
    mpc = rsnet.QuadrupedMpc()
    mu = [0.05, 0.05, 1.0, 1.0]
    # from rest, asked for 0.5 m/s: the front feet (mu 0.05) cannot push much sideways
    r = mpc.solve([0, 0, 0.32], [0, 0, 0], [0, 0, 0], [0, 0, 0], FEET, [1, 1, 1, 1], mu)
    assert r["solved"] and not r["fallback"], r["status"]
    f = r["forces"]
    assert f.shape == (4, 3) and r["plan"].shape == (10, 4, 3)
    for k in range(10):
        for leg in range(4):
            g = r["plan"][k, leg]
            assert math.hypot(g[0], g[1]) <= mu[leg] * g[2] + TOL_N
    # the rear feet, on mu 1.0, push harder than the front ones' cone would allow
    assert math.hypot(*f[2, :2]) / f[2, 2] > 0.1
    # at least the nominal weight (12 kg) carried (measured 197 N while it also accelerates)
    assert 0.9 * 12 * 9.81 < f[:, 2].sum() < 2.0 * 12 * 9.81


def test_mpc_swing_feet_get_no_force_and_bad_input_raises():
    mpc = rsnet.QuadrupedMpc(mass=12.0, inertia=(0.081, 0.268, 0.302))
    sched = np.array([[1, 0, 0, 1]] * 2 + [[0, 1, 1, 0]] * 2, bool)
    r = mpc.solve([0, 0, 0.31], [0, 0, 0], [0.4, 0, 0], [0, 0, 0], FEET, sched, 0.5)
    assert r["solved"]
    assert np.all(r["forces"][[1, 2]] == 0.0)
    assert np.all(r["plan"][2][[0, 3]] == 0.0) and r["plan"][2][1, 2] > 0
    with pytest.raises(ValueError, match="feet"):
        mpc.solve([0, 0, 0.3], [0, 0, 0], [0, 0, 0], [0, 0, 0], FEET[:3], [1, 1, 1, 1], 0.5)
    with pytest.raises(ValueError, match="contacts"):
        mpc.solve([0, 0, 0.3], [0, 0, 0], [0, 0, 0], [0, 0, 0], FEET, [1, 1, 1], 0.5)
    with pytest.raises(ValueError, match="cone"):
        rsnet.QuadrupedMpc(cone="round")
    # a bad mu is a failed solve with the fallback forces, not an exception
    r = mpc.solve([0, 0, 0.3], [0, 0, 0], [0, 0, 0], [0, 0, 0], FEET, [1, 1, 1, 1], [0.5, -1, 0.5, 0.5])
    assert not r["solved"] and r["fallback"] and "friction" in r["status"]


# MuJoCo picks its OpenGL backend when it is imported: offscreen OSMesa unless set (egl on GPUs)
os.environ.setdefault("MUJOCO_GL", "osmesa")
try:
    import mujoco

    from rsnet.go1.episode import Region, Task, run_episode
    from rsnet.go1.sim import TORQUE_LIMIT, Gains, build_model
except ImportError:  # only the MPC tests above run
    mujoco = None

needs_mujoco = pytest.mark.skipif(
    mujoco is None, reason="the MuJoCo tests need the mujoco wheel: pip install mujoco==3.17.0")


@needs_mujoco
def test_model_is_the_go1_of_unitrees_figures():
    m = build_model(0.8)
    assert m.nu == 12 and m.njnt == 13  # 12 hinges + the free joint
    assert abs(m.body_mass.sum() - 13.1) < 0.01  # go1_description: 12.84 kg + 3 rotors/leg
    assert np.allclose(np.abs(m.actuator_ctrlrange[:, 1]), TORQUE_LIMIT)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.camera("ground_cam").id >= 0


@needs_mujoco
def test_stands_one_second_and_trots_two_at_half_a_metre_per_second():
    task = Task("stand_trot", [Region(-50, 50, 0.8)], duration=3.0)
    r = run_episode(task, "oracle", Gains(stand_s=1.0), trace=True, stop_on_fall=False)
    tr = r.trace
    standing = tr["t"] < 1.0
    assert tr["com_z"][standing].min() > 0.30, "sagged while standing"
    assert r.success and r.min_com_z > 0.25
    # 0.5 m/s after a 0.5 s ramp: about 0.85 m in the 2 s of trot (measured 0.82)
    assert 0.6 < r.distance < 1.1, r.distance
    assert abs(tr["vx"][tr["t"] > 2.0].mean() - 0.5) < 0.08
    assert r.max_torque_ratio <= 1.0 and r.clipped_frac == 0.0  # measured peak 56 % of a limit
    assert r.cone_violation <= TOL_N
    assert r.failed_solves == 0 and r.solves > 250
    assert r.slip_per_m < 0.1  # measured 0.036 m of foot slip per metre


@needs_mujoco
def test_on_a_slick_plate_fixed_mu_half_slips_and_falls_where_the_oracle_walks():
    # mu 0.1 ground (the slick plate class), 2.5 s from a standing start.
    task = Task("slick", [Region(-50, 50, 0.1)], duration=2.5)
    fixed = run_episode(task, "fixed:0.5", stop_on_fall=False)
    oracle = run_episode(task, "oracle", stop_on_fall=False)
    # measured: fixed 0.5 slips 1.56 m and its CoM drops to 0.09 m; the oracle 0.62 m, 0.31 m
    assert fixed.slip_m > 1.0 and not fixed.success
    assert oracle.slip_m < 1.0 and oracle.success
    assert oracle.cone_violation <= TOL_N and fixed.cone_violation <= TOL_N
    assert oracle.max_torque_ratio < 1.0


@needs_mujoco
def test_a_short_monte_carlo_runs_and_the_oracle_walks():
    from rsnet.go1 import experiments as X

    est = X.load_estimates(str(SUBSET))
    assert set(est) >= {"asphalt", "slick_plate", "concrete"}
    rows = X.monte_carlo(est, episodes=10, seed=1, controllers=("fixed:0.5", "estimated", "oracle"),
                         duration=3.0)
    assert len(rows) == 30
    summ = {d["name"]: d for d in X.summary(rows)}
    assert summ["oracle"]["success"] >= 90
    for r in rows:
        assert r["cone_violation"] <= TOL_N
        assert r["max_torque_ratio"] <= 1.0
        assert 0.6 * 0.05 <= r["mu_true"] <= 1.0
        if r["controller"] == "oracle":
            assert r["tracking_norm"] == pytest.approx(1.0)
    assert "| oracle | 10 |" in X.table(list(summ.values()))


def _can_render():
    try:
        m = build_model(0.8)
        r = mujoco.Renderer(m, 24, 32)
        r.close()
        return True
    except Exception:  # no OSMesa/EGL library: apt-get install libosmesa6
        return False


@needs_mujoco
def test_the_trunk_camera_sees_the_slick_plate_ahead_through_the_map_path():
    if not _can_render():
        pytest.skip("no offscreen OpenGL for MuJoCo: apt-get install libosmesa6 (MUJOCO_GL=osmesa)")
    from rsnet.go1.camera import CameraEstimator, textured_model
    from rsnet.go1.sim import Go1

    task = Task("track", [Region(-50, 50, 0.7, name="asphalt"), Region(0.8, 1.4, 0.08, name="slick_plate")])
    model = textured_model(task, str(SUBSET), np.random.default_rng(0))
    robot = Go1(model)
    robot.reset(x=0.3)
    cam = CameraEstimator(model, hz=2.0)
    try:
        cam.update(robot.d, 0.0)
        assert cam.frames == 1
        near = cam.estimate(0.4, 0.75)   # asphalt between the camera and the plate
        plate = cam.estimate(0.85, 1.35)  # the slick plate 0.5-1 m ahead
        # measured with seed 0 (640 x 480): asphalt 0.30 (the network is cautious here),
        # the plate's near two thirds 0.12, its far third 0.39 (min 0.12)
        assert near is not None and plate is not None
        assert plate < 0.2 and near > plate + 0.1, (near, plate)
    finally:
        cam.close()
