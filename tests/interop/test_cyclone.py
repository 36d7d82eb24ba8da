"""`rsnet ros2` (cargo feature `ros2`: ros2-client over RustDDS) against Eclipse Cyclone DDS,
the middleware behind `rmw_cyclonedds_cpp`, from the `cyclonedds` wheel: no ROS installed.

Cyclone publishes what a robot would, with ROS 2's DDS names (topic `/a/b` is `rt/a/b`, type
`pkg/msg/T` is `pkg::msg::dds_::T_`, final structs, XCDR1 little-endian): a camera frame
best effort, its CameraInfo, odometry and a goal. It checks

* the OccupancyGrid the node publishes holds the cells `rsnet map` writes for the same frame
  and camera (`layer_cost.npy`, in OccupancyGrid values),
* the first Twist is the command `rsnet plan` computes for one planner cycle on that map from
  the odometry pose towards the goal (carried into the map's frame), every Twist is finite,
  and the last one is the zero command the node leaves the robot with,
* QoS: a best-effort and a reliable camera both reach the node, and a Cyclone participant that
  joins after the last map was published still gets it (transient local),
* lying messages (rows that are not there, an unknown encoding, a step shorter than a row, an
  absurd size, a sample too short for an Image, a CameraInfo without focal lengths) are
  counted and skipped, and the node goes on mapping the valid frames that follow.

It runs on loopback only, in a DDS domain of its own, each wait bounded; the node exits by
itself after `--max-frames`. Needs `target/release/rsnet` built with `--features ros2`
(`$RSNET_BIN` overrides) and `pip install cyclonedds numpy pillow pytest`; not the rsnet Python
package. See docs/ros2_interop.md.
"""

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
FRAME = REPO / "assets" / "sample" / "frame.png"
CAMERA = REPO / "assets" / "sample" / "camera.yaml"
# Both `rsnet map` and the node: the sample frame through the sample camera on the CPU.
PERCEPTION = ["--backend", "cpu", "--camera", str(CAMERA)]
PLANNER = ["--samples", "256", "--horizon", "40", "--seed", "0"]
MAX_FRAMES = 4
# The node's whole run, all phases; each wait below has its own, shorter, bound.
BUDGET_S = 100.0

# A domain the Rust node test (100..219) does not use; ports 7400 + 250·domain + ….
DOMAIN = 10 + os.getpid() % 90
# Loopback only, unicast discovery (Linux's `lo` has no multicast): Cyclone sends SPDP to
# 127.0.0.1's well-known ports of participant indices 0..MaxAutoParticipantIndex; RustDDS
# sends its SPDP to 127.0.0.1's ports of indices 0..11 as well as to multicast.
CYCLONE_XML = f"""<CycloneDDS><Domain Id="any">
  <General><Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
    <AllowMulticast>false</AllowMulticast></General>
  <Discovery><ParticipantIndex>auto</ParticipantIndex>
    <MaxAutoParticipantIndex>11</MaxAutoParticipantIndex>
    <Peers><Peer address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"""
os.environ["CYCLONEDDS_URI"] = CYCLONE_XML

if os.environ.get("CI"):
    import cyclonedds  # noqa: F401  (in CI a missing wheel is a failure, not a skip)
else:
    pytest.importorskip("cyclonedds", reason="pip install cyclonedds")

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ros2_types as m  # noqa: E402


def rsnet_bin() -> Path:
    if "RSNET_BIN" in os.environ:
        return Path(os.environ["RSNET_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "release" / "rsnet"


def run_rsnet(*args) -> str:
    p = subprocess.run(
        [str(rsnet_bin()), *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0, f"rsnet {' '.join(map(str, args))}:\n{p.stderr}"
    return p.stdout


def cost_to_occupancy(cost: np.ndarray) -> np.ndarray:
    """rsnet's `cost_to_occupancy` (src/planner/map_image.rs): costmap_2d bytes to
    OccupancyGrid values, as the node and `rsnet map --write-bag` publish them."""
    c = cost.astype(np.int32)
    occ = 1 + 97 * (c - 1) // 251
    occ = np.where(c == 0, 0, occ)
    occ = np.where(c == 253, 99, occ)
    occ = np.where(c == 254, 100, occ)
    occ = np.where(c == 255, -1, occ)
    return occ.astype(np.int8)


def read_frame():
    from PIL import Image

    with Image.open(FRAME) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.uint8)
    return rgb


def camera_k():
    """fx, fy, cx, cy and size of assets/sample/camera.yaml (the test reads the few fields it
    publishes as CameraInfo; the node's --camera reads the file itself)."""
    text = CAMERA.read_text()
    get = lambda key: text.split(key + ":")[1].split("\n")[0].strip()  # noqa: E731
    k = json.loads(text.split("camera_matrix:")[1].split("data:")[1].split("}")[0])
    return int(get("image_width")), int(get("image_height")), [float(v) for v in k]


def qos(reliable: bool, transient_local: bool = False, depth: int = 1) -> Qos:
    """ROS 2's profiles as rmw_cyclonedds sets them, XCDR1 (what rmw_cyclonedds writes)."""
    return Qos(
        Policy.Reliability.Reliable(duration(seconds=1))
        if reliable
        else Policy.Reliability.BestEffort,
        Policy.Durability.TransientLocal
        if transient_local
        else Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


class Node:
    """`rsnet ros2` as a subprocess: stdout's JSON lines collected by a thread, stderr in a
    file (read while it runs for the warnings)."""

    def __init__(self, args, stderr_path: Path):
        self.stderr_path = stderr_path
        self.events = []
        self.lock = threading.Lock()
        self.proc = subprocess.Popen(
            [str(rsnet_bin()), "ros2", *args],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=open(stderr_path, "w"),
            text=True,
        )
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            ev = json.loads(line)
            with self.lock:
                self.events.append(ev)

    def of(self, kind):
        with self.lock:
            return [e for e in self.events if e.get("event") == kind]

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self):
        if self.alive():
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.reader.join(timeout=5)


def wait_until(what, cond, timeout, node, every=None, step=0.05):
    """Polls `cond` (calling `every` each `step`) until it holds; fails after `timeout` s or
    when the node dies, with the node's stderr."""
    end = time.monotonic() + timeout
    while True:
        if every:
            every()
        r = cond()
        if r:
            return r
        if not node.alive():
            pytest.fail(f"the node exited while waiting for {what}:\n{node.stderr()}")
        if time.monotonic() > end:
            pytest.fail(f"no {what} within {timeout} s; the node's stderr:\n{node.stderr()}")
        time.sleep(step)


def samples(reader, ty):
    """The data samples waiting on `reader`: Cyclone also hands out `InvalidSample`s, which
    carry only an instance state change (a writer that went away when the node exited)."""
    return [x for x in reader.take(N=1000) if isinstance(x, ty)]


def yaw_quaternion(yaw):
    return m.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def test_rsnet_ros2_against_cyclone_dds(tmp_path):
    t_start = time.monotonic()
    exe = rsnet_bin()
    assert exe.is_file(), f"no rsnet at {exe}: cargo build --release --features ros2"
    probe = subprocess.run(
        [str(exe), "ros2", "--image-topic", "/x", "--control-hz", "0"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert "built without the ROS 2 node" not in probe.stderr, (
        f"{exe} has no ROS 2 node: cargo build --release --features ros2 --bin rsnet"
    )

    # The reference: `rsnet map` of the same frame with the same camera.
    ref = tmp_path / "ref"
    run_rsnet("map", *PERCEPTION, "-o", ref, FRAME)
    ref_cost = np.load(ref / "layer_cost.npy")  # height × width, row-major from cell (0, 0)
    want = cost_to_occupancy(ref_cost).reshape(-1)
    h_cells, w_cells = ref_cost.shape
    assert (want >= 0).sum() > 1000, "the reference map is nearly all unknown"
    assert len(set(want[want >= 0].tolist())) >= 2, "the reference map has one value"
    layers = (ref / "layers.yaml").read_text()
    resolution = float(layers.split("resolution:")[1].split("\n")[0])
    origin = json.loads(layers.split("origin:")[1].split("#")[0])

    # The goal: 3 m ahead and 0.5 m left of where the robot stood when the frame was taken,
    # on the grid (x 0..8 m, y −4..4 m), written in the odometry frame, where the robot is
    # at (1, 2) heading 0.3 rad.
    ox, oy, oyaw = 1.0, 2.0, 0.3
    gx_map, gy_map = 3.0, 0.5
    c, s = math.cos(oyaw), math.sin(oyaw)
    goal_odom = (ox + c * gx_map - s * gy_map, oy + s * gx_map + c * gy_map)
    plan = json.loads(
        run_rsnet(
            "plan", "--backend", "cpu", "--map", ref / "costmap.yaml",
            "--start", "0,0,0", "--goal", f"{gx_map},{gy_map}", "--iters", "1", *PLANNER,
        )
    )
    want_v, want_w = plan["control"]["v"], plan["control"]["w"]

    node = Node(
        [
            *PERCEPTION,
            "--image-topic", "/cyclone_cam/image_raw",
            "--camera-info-topic", "/cyclone_cam/camera_info",
            "--odom-topic", "/odom",
            "--goal-topic", "/goal_pose",
            *PLANNER,
            "--control-hz", "20",
            "--max-frames", str(MAX_FRAMES),
            "--domain-id", str(DOMAIN),
        ],
        tmp_path / "node.stderr",
    )
    try:
        _exchange(node, tmp_path, want, (w_cells, h_cells), resolution, origin,
                  goal_odom, (ox, oy, oyaw), (gx_map, gy_map), (want_v, want_w), t_start)
    finally:
        node.stop()


def _exchange(node, tmp_path, want, size, resolution, origin, goal_odom, odom_pose,
              goal_map, want_cmd, t_start):
    dp = DomainParticipant(DOMAIN)
    t_img = Topic(dp, "rt/cyclone_cam/image_raw", m.Image)
    t_info = Topic(dp, "rt/cyclone_cam/camera_info", m.CameraInfo)
    t_odom = Topic(dp, "rt/odom", m.Odometry)
    t_goal = Topic(dp, "rt/goal_pose", m.PoseStamped)
    t_grid = Topic(dp, "rt/rsnet/costmap", m.OccupancyGrid)
    t_twist = Topic(dp, "rt/cmd_vel", m.Twist)
    t_labels = Topic(dp, "rt/rsnet/labels", m.Image)
    # Camera, camera_info and odometry best effort as drivers publish them ("sensor data");
    # the goal reliable as RViz publishes it.
    img_w = DataWriter(dp, t_img, qos=qos(False))
    # A camera driver that publishes reliable: the node's best-effort reader matches it too.
    img_reliable_w = DataWriter(dp, t_img, qos=qos(True))
    info_w = DataWriter(dp, t_info, qos=qos(False))
    odom_w = DataWriter(dp, t_odom, qos=qos(False))
    goal_w = DataWriter(dp, t_goal, qos=qos(True))
    # The map as Nav2 / RViz subscribe to a map: reliable, transient local.
    grid_r = DataReader(dp, t_grid, qos=qos(True, True))
    twist_r = DataReader(dp, t_twist, qos=qos(True, depth=1000))
    labels_r = DataReader(dp, t_labels, qos=qos(True, depth=4))

    rgb = read_frame()
    fh, fw, _ = rgb.shape
    cam_w, cam_h, k = camera_k()
    assert (cam_w, cam_h) == (fw, fh)
    pixels = rgb.reshape(-1).tolist()

    def header(sec, frame="camera"):
        return m.Header(stamp=m.Time(sec=sec, nanosec=7), frame_id=frame)

    def image(sec, **over):
        f = dict(header=header(sec), height=fh, width=fw, encoding="rgb8",
                 is_bigendian=0, step=fw * 3, data=pixels)
        f.update(over)
        return m.Image(**f)

    def info(kk):
        return m.CameraInfo(header=header(0), height=fh, width=fw, distortion_model="plumb_bob",
                            d=[0.0] * 5, k=kk, r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                            p=[kk[0], 0, kk[2], 0, 0, kk[4], kk[5], 0, 0, 0, 1.0, 0])

    ox, oy, oyaw = odom_pose
    odom = m.Odometry(
        header=header(0, "odom"), child_frame_id="base_link",
        pose=m.PoseWithCovariance(
            pose=m.Pose(position=m.Point(x=ox, y=oy, z=0.0), orientation=yaw_quaternion(oyaw)),
            # non-zero, as a real odometry's: the node reads past it to the twist
            covariance=[0.01 * (i + 1) for i in range(36)],
        ),
        twist=m.TwistWithCovariance(covariance=[0.5] * 36),
    )
    goal = m.PoseStamped(header=header(0, "odom"),
                         pose=m.Pose(position=m.Point(x=goal_odom[0], y=goal_odom[1], z=0.0)))

    grids, twists, labels = [], [], []
    sent = {}  # stamp sec of each valid frame sent -> phase

    def pump(state=True):
        if state:
            info_w.write(info(k))
            odom_w.write(odom)
            goal_w.write(goal)
        grids.extend(samples(grid_r, m.OccupancyGrid))
        twists.extend(samples(twist_r, m.Twist))
        labels.extend(samples(labels_r, m.Image))

    last_image = [0.0]
    next_sec = [100]

    def send_frames(phase, writer):
        def every():
            pump()
            if time.monotonic() - last_image[0] > 0.7:
                sec = next_sec[0]
                next_sec[0] += 1
                writer.write(image(sec))
                sent[sec] = phase
                last_image[0] = time.monotonic()
        return every

    # Phase A: frames (best effort) until one is mapped, published, and planned on.
    wait_until("first mapped frame", lambda: node.of("frame"), 40, node, send_frames("A", img_w))
    first = wait_until("cycle-0 command", lambda: [c for c in node.of("command")
                                                   if c.get("cycle") == 0], 10, node, pump)[0]
    wait_until("OccupancyGrid on Cyclone", lambda: grids, 10, node, pump)
    wait_until("Twist on Cyclone", lambda: twists, 10, node, pump)
    wait_until("label image on Cyclone", lambda: labels, 10, node, pump)

    w_cells, h_cells = size
    for g in grids:
        assert g.header.frame_id == "camera"
        assert sent.get(g.header.stamp.sec) == "A", g.header.stamp
        assert (g.info.width, g.info.height) == (w_cells, h_cells)
        assert np.float32(g.info.resolution) == np.float32(resolution)
        assert (g.info.origin.position.x, g.info.origin.position.y) == tuple(
            float(np.float32(v)) for v in origin)
        got = np.array(g.data, dtype=np.int8)
        assert got.shape == want.shape
        diff = np.flatnonzero(got != want)
        assert diff.size == 0, (
            f"{diff.size} of {want.size} cells differ from rsnet map's, e.g. cell "
            f"{diff[0]}: {got[diff[0]]} vs {want[diff[0]]}")
    for lab in labels:
        assert (lab.width, lab.height, lab.step, lab.encoding) == (fw, fh, fw * 3, "rgb8")
        assert len(lab.data) == fw * fh * 3

    # The first planner cycle: from the odometry pose (the map's anchor: state 0) towards the
    # goal carried into the map's frame; `rsnet plan`'s command for one cycle on the same map.
    assert first["goal_on_map"] is True, first
    assert first["state_in_map"] == {"x": 0.0, "y": 0.0, "theta": 0.0}, first
    assert abs(first["goal_in_map"][0] - goal_map[0]) < 1e-9, first
    assert abs(first["goal_in_map"][1] - goal_map[1]) < 1e-9, first
    want_v, want_w = want_cmd
    # both print the planner's f32 command (the node through f64, `rsnet plan` as f32)
    assert np.float32(first["v"]) == np.float32(want_v), (first, want_cmd)
    assert np.float32(first["w"]) == np.float32(want_w), (first, want_cmd)
    assert want_v > 0, "the goal is ahead: the first command drives forwards"
    wait_until("the cycle-0 Twist on Cyclone",
               lambda: any(np.float32(t.linear.x) == np.float32(want_v)
                           and np.float32(t.angular.z) == np.float32(want_w) for t in twists),
               10, node, pump)

    # Phase B: no new frame; a participant that joins now still gets the last map. First
    # let a frame still in flight (sent before the first was mapped, on a slow machine) land.
    seen = [len(node.of("frame")), time.monotonic()]

    def settled():
        n = len(node.of("frame"))
        if n != seen[0]:
            seen[:] = [n, time.monotonic()]
        return time.monotonic() - seen[1] > 1.0

    wait_until("the node to settle", settled, 15, node, lambda: pump())
    frames_before = len(node.of("frame"))
    assert frames_before < MAX_FRAMES, "too many frames mapped before the lies"
    last_sec = node.of("frame")[-1]["stamp"]["sec"]
    late_dp = DomainParticipant(DOMAIN)
    late_r = DataReader(late_dp, Topic(late_dp, "rt/rsnet/costmap", m.OccupancyGrid),
                        qos=qos(True, True))
    late = []
    wait_until("the latched map on a late subscriber",
               lambda: late.extend(samples(late_r, m.OccupancyGrid)) or late, 20, node, pump)
    assert len(node.of("frame")) == frames_before, "a frame was mapped meanwhile"
    assert late[-1].header.stamp.sec == last_sec
    assert np.array_equal(np.array(late[-1].data, dtype=np.int8), want)

    # Phase C: lying messages, one at a time; each must be warned about and skipped.
    bad_writer_dp = DomainParticipant(DOMAIN)  # another type under Image_'s name: own participant
    short_w = DataWriter(bad_writer_dp, Topic(bad_writer_dp, "rt/cyclone_cam/image_raw",
                                              m.ImageHeaderOnly), qos=qos(False))
    truncated = fw * 3 * (fh // 2)
    cases = [
        ("rows missing (height·step > len(data))",
         lambda: img_w.write(image(900, data=pixels[:truncated])), "truncated"),
        ("unknown encoding", lambda: img_w.write(image(901, encoding="yuv422_yuy2")),
         "unsupported encoding"),
        ("step shorter than a row", lambda: img_w.write(image(902, step=fw)),
         "is less than width"),
        ("absurd size", lambda: img_w.write(image(903, width=1 << 20, height=1 << 20,
                                                  step=3 << 20, data=[1, 2, 3])),
         "must be non-empty and within"),
        ("a sample too short for an Image",
         lambda: short_w.write(m.ImageHeaderOnly(header=header(904), height=fh)),
         "could not be read"),
        ("CameraInfo without focal lengths", lambda: info_w.write(info([0.0] * 9)),
         "camera matrix k has no positive finite focal lengths"),
    ]
    for what, send, needle in cases:
        before = node.stderr().count(needle)
        last = [0.0]

        def every():
            pump(state=False)  # nothing valid that could hide the bad one
            if time.monotonic() - last[0] > 1.0:
                send()
                last[0] = time.monotonic()

        wait_until(f"a warning for {what} ({needle!r})",
                   lambda: node.stderr().count(needle) > before, 10, node, every)
    assert len(node.of("frame")) == frames_before, "a lying frame was mapped"

    # Phase D: valid frames again, from the reliable writer; the node maps them until
    # --max-frames and exits.
    phase_d = send_frames("D", img_reliable_w)
    end = time.monotonic() + 30
    while node.alive():
        assert time.monotonic() < end, f"the node did not finish:\n{node.stderr()}"
        phase_d()
        time.sleep(0.05)
    assert node.proc.wait() == 0, node.stderr()
    node.reader.join(timeout=5)
    time.sleep(0.5)  # what was in flight
    pump(state=False)
    err = node.stderr()
    frames = node.of("frame")
    assert len(frames) == MAX_FRAMES, frames
    assert any(sent.get(f["stamp"]["sec"]) == "D" for f in frames), "no frame mapped after"
    assert any(sent.get(g.header.stamp.sec) == "D" for g in grids), "no grid after the lies"
    for g in grids:
        assert np.array_equal(np.array(g.data, dtype=np.int8), want)
    stats = err.strip().splitlines()[-1]
    assert f"{MAX_FRAMES} frames processed" in stats, err
    skipped = int(stats.split(" messages skipped")[0].rsplit(" ", 1)[1])
    assert skipped >= len(cases), stats
    commands = node.of("command")
    assert twists and commands
    for t in twists:
        v, w = t.linear.x, t.angular.z
        assert math.isfinite(v) and math.isfinite(w), t
        assert (t.linear.y, t.linear.z, t.angular.x, t.angular.y) == (0, 0, 0, 0), t
        assert any(np.float32(c["v"]) == np.float32(v) and np.float32(c["w"]) == np.float32(w)
                   for c in commands) or (v, w) == (0.0, 0.0), f"{t} was not printed"
    assert (twists[-1].linear.x, twists[-1].angular.z) == (0.0, 0.0), "no final zero command"
    assert time.monotonic() - t_start < BUDGET_S, f"took {time.monotonic() - t_start:.0f} s"
    print(f"cyclone interop: {len(grids)} grids, {len(twists)} twists, {len(commands)} "
          f"commands, {skipped} skipped, {time.monotonic() - t_start:.1f} s; {stats}")
