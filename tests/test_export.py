"""ROS bags of runs, read back with rosbags and the mcap reader and compared with the arrays."""

from __future__ import annotations

import math
import subprocess
import sys
import tracemalloc
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import platoon
from platoon.cli import main
from platoon.config import Scenario

rosbags_highlevel = pytest.importorskip("rosbags.highlevel")
typesys = pytest.importorskip("rosbags.typesys")
mcap_reader = pytest.importorskip("mcap.reader")

FORMATS = ("mcap", "rosbag2", "rosbag1")
SUFFIX = {"mcap": ".mcap", "rosbag2": "", "rosbag1": ".bag"}
#: The ROS 1 md5 sums of the standard definitions (as rosmsg md5 prints them).
ROS1_MD5 = {
    "tf2_msgs/msg/TFMessage": "94810edda583a504dfda3829e70d7eec",
    "nav_msgs/msg/Odometry": "cd5e73d190d741a2f92e81eda573aca7",
    "sensor_msgs/msg/LaserScan": "90c7ef2dc6895d81024acba2ac42f369",
}


# --------------------------------------------------------------------------- runs


@pytest.fixture(scope="module")
def robots3() -> platoon.Trajectory:
    """reference-robots-3, 300 steps (31 rows), a scan every 5th row (7 scans)."""
    d = platoon.load_scenario("reference-robots-3").to_dict()
    d["laser"]["record_scan_every"] = 5
    d["steps"] = 300
    traj = platoon.simulate(Scenario.from_dict(d), progress=False)
    assert traj.scan is not None and traj.scan.shape == (7, 3, 1081)
    return traj


@pytest.fixture(scope="module")
def circle3() -> platoon.Trajectory:
    return platoon.simulate(
        platoon.load_scenario("reference-circle-3").with_(steps=120), progress=False
    )


@pytest.fixture(scope="module")
def knot() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("knot-3d").with_(steps=150), progress=False)


def _big(n: int, steps: int, record_every: int) -> Scenario:
    g = 2 * math.pi / n
    return platoon.Scenario(
        name=f"big-{n}",
        path=platoon.Circle(radius=2.0),
        control=platoon.Control(k=2.0, speed=0.5, kw=1.0, D=g),
        spacing=platoon.Spacing(d_opt=g, r=0.5 * g, r_top=0.1 * g),
        robots=platoon.Robots(count=n, layout="random", seed=3),
        steps=steps,
        dt=0.02,
        record_every=record_every,
    )


@pytest.fixture(scope="module")
def big(tmp_path_factory: pytest.TempPathFactory) -> platoon.Trajectory:
    """10^4 robots, 3 rows, streamed to disk and loaded back memory-mapped."""
    d = tmp_path_factory.mktemp("big")
    platoon.simulate(_big(10_000, 20, 10), stream_to=d, progress=False)
    traj = platoon.load_trajectory(d)
    assert isinstance(traj.x, np.memmap) and len(traj) == 3
    return traj


# --------------------------------------------------------------------------- reading back


def _store(fmt: str) -> Any:
    """rosbags' standard type store of the format (plus tf2_msgs for ROS 1)."""
    if fmt == "rosbag1":
        store = typesys.get_typestore(typesys.Stores.ROS1_NOETIC)
        store.register(
            typesys.get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
        return store
    return typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)


def read_bag(path: Path, fmt: str) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, Any]]:
    """Every message by topic as (bag time, message), deserialized with the standard type store
    (and, as a cross-check, with the definitions the bag carries); and the connections."""
    store = _store(fmt)
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with rosbags_highlevel.AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, ns, raw in reader.messages():
            if fmt == "rosbag1":
                msg = store.deserialize_ros1(raw, conn.msgtype)
            else:
                msg = store.deserialize_cdr(raw, conn.msgtype)
            embedded = reader.deserialize(raw, conn.msgtype)
            assert repr(embedded).replace("__", "") == repr(msg).replace("__", "")
            out[conn.topic].append((ns, msg))
    return dict(out), conns


def ns_of(t: np.ndarray, epoch: float = 0.0) -> np.ndarray:
    return round(epoch * 1e9) + np.rint(np.asarray(t) * 1e9).astype(np.int64)


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def quat(q: Any) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w])


def vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of the unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rodrigues(r: np.ndarray) -> np.ndarray:
    """exp of the rotation vector ``r``."""
    a = np.linalg.norm(r)
    if a == 0:
        return np.eye(3)
    k = r / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def export(traj: platoon.Trajectory, d: Path, fmt: str, **options: Any) -> Path:
    p = traj.export(d / f"{traj.scenario.name}{SUFFIX[fmt]}", fmt, **options)
    assert p == d / f"{traj.scenario.name}{SUFFIX[fmt]}"
    assert not [q for q in d.iterdir() if q.name.startswith(".")]  # no temporary left
    return p


# --------------------------------------------------------------------------- checks


def check_rows(msgs: dict[str, list[tuple[int, Any]]], topic: str, ns: np.ndarray) -> list[Any]:
    """The topic has one message per row, at bag times and header stamps ``ns``."""
    got = msgs[topic]
    assert [t for t, _ in got] == ns.tolist(), topic
    if hasattr(got[0][1], "header"):
        assert [stamp_ns(m.header) for _, m in got] == ns.tolist(), topic
    return [m for _, m in got]


def check_platoon_topics(msgs: dict, traj: platoon.Trajectory, ns: np.ndarray) -> None:
    """/platoon/w, /platoon/repulsion and /platoon/w_star equal the arrays, row by row."""
    for topic, arr in (("/platoon/w", traj.w), ("/platoon/repulsion", traj.repulsion)):
        rows = check_rows(msgs, topic, ns)
        for k, m in enumerate(rows):
            assert m.layout.dim[0].label == "robot" and m.layout.dim[0].size == traj.n_robots
            np.testing.assert_array_equal(m.data, arr[k])
    stars = check_rows(msgs, "/platoon/w_star", ns)
    np.testing.assert_array_equal([m.data for m in stars], traj.w_star)


def check_path(msgs: dict, traj: platoon.Trajectory, ns0: int) -> None:
    """/path: once, at the first row, 2000 points f(w) over a period, heading along +-f'."""
    [(t, path)] = msgs["/path"]
    assert t == ns0 and stamp_ns(path.header) == ns0 and path.header.frame_id == "odom"
    assert traj.period is not None
    w = np.linspace(0.0, traj.period, 2000)
    f, df = traj.scenario.path.eval(w)
    assert len(path.poses) == 2000
    pts = np.array([vec(p.pose.position) for p in path.poses])
    np.testing.assert_array_equal(pts[:, : traj.dim], f)
    if traj.dim == 2:
        assert not pts[:, 2].any()
    sign = math.copysign(1.0, traj.scenario.control.speed)
    for p, d in zip(path.poses[::97], df[::97], strict=True):
        ex = matrix(quat(p.pose.orientation))[:, 0]
        np.testing.assert_allclose(ex[: traj.dim], sign * d / np.linalg.norm(d), atol=1e-12)


def check_odometry_numeric(msgs: dict, traj: platoon.Trajectory, ns: np.ndarray) -> None:
    """Point robots: poses at x, heading along the tangent in the direction of travel (no
    roll), twist from forward differences in the robot's frame; /tf the same poses."""
    n, dim, rows = traj.n_robots, traj.dim, len(traj)
    sign = math.copysign(1.0, traj.scenario.control.speed)
    tangent = traj.scenario.path.eval(traj.w.ravel())[1].reshape(rows, n, dim)
    tfs = check_rows(msgs, "/tf", ns)
    for i in range(n):
        odoms = check_rows(msgs, f"/robot_{i}/odom", ns)
        for k, m in enumerate(odoms):
            assert m.header.frame_id == "odom" and m.child_frame_id == f"robot_{i}/base_link"
            p, q = vec(m.pose.pose.position), quat(m.pose.pose.orientation)
            np.testing.assert_array_equal(p[:dim], traj.x[k, i])
            assert dim == 3 or p[2] == 0.0
            np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-14)
            R = matrix(q)
            u = sign * tangent[k, i] / np.linalg.norm(tangent[k, i])
            np.testing.assert_allclose(R[:dim, 0], u, atol=1e-12)
            assert abs(R[2, 1]) < 1e-12  # no roll: the robot's y axis stays level
            if dim == 2:
                assert q[0] == 0.0 and q[1] == 0.0
            j = min(k, rows - 2)  # the last row repeats the pair before it
            dt = traj.t[j + 1] - traj.t[j]
            lin, ang = vec(m.twist.twist.linear), vec(m.twist.twist.angular)
            world = np.zeros(3)
            world[:dim] = (traj.x[j + 1, i] - traj.x[j, i]) / dt
            np.testing.assert_allclose(R @ lin, world, rtol=1e-9, atol=1e-9)
            q0, q1 = (quat(odoms[jj].pose.pose.orientation) for jj in (j, j + 1))
            np.testing.assert_allclose(
                matrix(q0) @ rodrigues(ang * dt), matrix(q1), rtol=1e-9, atol=1e-9
            )
            if dim == 2:
                yaw = [math.atan2(d[1], d[0]) for d in sign * tangent[j : j + 2, i]]
                turn = math.remainder(yaw[1] - yaw[0], 2 * math.pi)
                assert ang[0] == 0 and ang[1] == 0
                assert ang[2] == pytest.approx(turn / dt, rel=1e-9, abs=1e-9)
            link = tfs[k].transforms[i]
            assert link.header.frame_id == "odom" and link.child_frame_id == f"robot_{i}/base_link"
            np.testing.assert_array_equal(vec(link.transform.translation), p)
            np.testing.assert_array_equal(quat(link.transform.rotation), q)
    assert all(len(m.transforms) == n for m in tfs)


def check_robot_mode(msgs: dict, traj: platoon.Trajectory, ns: np.ndarray) -> None:
    """Robot runs: odometry and /tf at the true poses, twist (v, 0, 0), (0, 0, omega) from cmd,
    goals, scans with the laser's angles and the recorded ranges, the mount on /tf_static."""
    assert traj.pose is not None and traj.cmd is not None and traj.goal is not None
    mode = traj.scenario.robot_mode
    assert mode is not None and mode.laser is not None
    laser = mode.laser
    tfs = check_rows(msgs, "/tf", ns)
    for i in range(traj.n_robots):
        odoms = check_rows(msgs, f"/robot_{i}/odom", ns)
        goals = check_rows(msgs, f"/robot_{i}/goal", ns)
        for k, (m, g) in enumerate(zip(odoms, goals, strict=True)):
            x, y, th = traj.pose[k, i]
            np.testing.assert_array_equal(vec(m.pose.pose.position), [x, y, 0.0])
            q = quat(m.pose.pose.orientation)
            np.testing.assert_array_equal(q, [0.0, 0.0, math.sin(th / 2), math.cos(th / 2)])
            v, omega = traj.cmd[k, i]
            np.testing.assert_array_equal(vec(m.twist.twist.linear), [v, 0.0, 0.0])
            np.testing.assert_array_equal(vec(m.twist.twist.angular), [0.0, 0.0, omega])
            np.testing.assert_array_equal(m.pose.covariance, np.zeros(36))
            assert g.header.frame_id == "odom"
            np.testing.assert_array_equal(vec(g.pose.position), [*traj.goal[k, i], 0.0])
            np.testing.assert_array_equal(quat(g.pose.orientation), [0, 0, 0, 1])
            link = tfs[k].transforms[i]
            assert link.child_frame_id == f"robot_{i}/base_link"
            np.testing.assert_array_equal(vec(link.transform.translation), [x, y, 0.0])
            np.testing.assert_array_equal(quat(link.transform.rotation), q)
    # Scans, at their own times, in each robot's laser frame.
    assert traj.scan is not None and traj.scan_t is not None
    scan_ns = ns_of(traj.scan_t) + (ns[0] - ns_of(traj.t[:1])[0])
    f32 = np.float32
    for i in range(traj.n_robots):
        scans = check_rows(msgs, f"/robot_{i}/scan", scan_ns)
        for j, s in enumerate(scans):
            assert s.header.frame_id == f"robot_{i}/laser"
            assert s.ranges.dtype == np.float32
            np.testing.assert_array_equal(s.ranges, traj.scan[j, i])
            assert f32(s.angle_min) == f32(-laser.fov / 2)
            assert f32(s.angle_max) == f32(laser.fov / 2)
            assert f32(s.angle_increment) == f32(laser.fov / (laser.samples - 1))
            assert f32(s.range_min) == f32(laser.range_min)
            assert f32(s.range_max) == f32(laser.range_max)
            assert len(s.intensities) == 0
    [(t, static)] = msgs["/tf_static"]
    assert t == ns[0] and len(static.transforms) == traj.n_robots
    for i, link in enumerate(static.transforms):
        assert link.header.frame_id == f"robot_{i}/base_link"
        assert link.child_frame_id == f"robot_{i}/laser"
        mx, my, mth = laser.mount
        np.testing.assert_array_equal(vec(link.transform.translation), [mx, my, 0.0])
        np.testing.assert_allclose(
            quat(link.transform.rotation), [0, 0, math.sin(mth / 2), math.cos(mth / 2)]
        )


def check_mcap(path: Path, msgs: dict[str, list[tuple[int, Any]]]) -> None:
    """The mcap package's reader sees the same channels, schemas, counts and log times."""
    with path.open("rb") as fh:
        reader = mcap_reader.make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts = summary.statistics.channel_message_counts
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == set(msgs)
        for topic, ch in by_topic.items():
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "ros2msg" and ch.message_encoding == "cdr"
            assert schema.name == msgs[topic][0][1].__msgtype__
            assert counts[ch.id] == len(msgs[topic])
        times: dict[str, list[int]] = defaultdict(list)
        for _, channel, message in reader.iter_messages(log_time_order=True):
            assert message.publish_time == message.log_time
            times[channel.topic].append(message.log_time)
    for topic, got in msgs.items():
        assert times[topic] == [t for t, _ in got], topic


def check_connections(conns: dict[str, Any], fmt: str) -> None:
    """Message types carry the standard definitions: ROS 1 md5 sums as rosmsg computes them;
    the latched topics are latched (ROS 1) or transient-local (ROS 2)."""
    store = _store(fmt)
    for topic, c in conns.items():
        latched = topic in ("/path", "/tf_static")
        if fmt == "rosbag1":
            assert c.digest == store.generate_msgdef(c.msgtype)[1]
            if c.msgtype in ROS1_MD5:
                assert c.digest == ROS1_MD5[c.msgtype]
            assert (c.ext.latching == 1) == latched, topic
        else:
            qos = c.ext.offered_qos_profiles
            assert bool(qos and qos[0].durability.name == "TRANSIENT_LOCAL") == latched, topic


# --------------------------------------------------------------------------- tests


@pytest.mark.parametrize("fmt", FORMATS)
def test_robot_run_bag_has_every_value(robots3, tmp_path, fmt):
    p = export(robots3, tmp_path, fmt)
    msgs, conns = read_bag(p, fmt)
    names = {f"/robot_{i}/{t}" for i in range(3) for t in ("odom", "goal", "scan")}
    base = {"/path", "/tf", "/tf_static", "/platoon/w", "/platoon/repulsion", "/platoon/w_star"}
    assert set(msgs) == names | base
    ns = ns_of(robots3.t)
    check_robot_mode(msgs, robots3, ns)
    check_platoon_topics(msgs, robots3, ns)
    check_path(msgs, robots3, int(ns[0]))
    check_connections(conns, fmt)
    if fmt == "rosbag1":
        assert [m.header.seq for _, m in msgs["/robot_0/odom"]] == list(range(len(robots3)))
    if fmt == "mcap":
        check_mcap(p, msgs)
    if fmt == "rosbag2":
        assert (p / "metadata.yaml").is_file() and (p / f"{p.name}.db3").is_file()


@pytest.mark.parametrize("fmt", FORMATS)
def test_point_robots_bag_has_tangent_headings_and_finite_difference_twists(circle3, tmp_path, fmt):
    p = export(circle3, tmp_path, fmt)
    msgs, conns = read_bag(p, fmt)
    assert set(msgs) == {
        "/path", "/tf", "/robot_0/odom", "/robot_1/odom", "/robot_2/odom",
        "/platoon/w", "/platoon/repulsion", "/platoon/w_star",
    }  # fmt: skip
    ns = ns_of(circle3.t)
    check_odometry_numeric(msgs, circle3, ns)
    check_platoon_topics(msgs, circle3, ns)
    check_path(msgs, circle3, int(ns[0]))
    check_connections(conns, fmt)
    if fmt == "mcap":
        check_mcap(p, msgs)


@pytest.mark.parametrize("fmt", ["mcap", "rosbag1"])
def test_3d_run_exports_full_orientations(knot, tmp_path, fmt):
    assert knot.dim == 3
    p = export(knot, tmp_path, fmt)
    msgs, _ = read_bag(p, fmt)
    ns = ns_of(knot.t)
    check_odometry_numeric(msgs, knot, ns)
    check_platoon_topics(msgs, knot, ns)
    check_path(msgs, knot, int(ns[0]))
    # The knot climbs and dives: the orientations really pitch.
    pitch = [abs(matrix(quat(m.pose.pose.orientation))[2, 0]) for _, m in msgs["/robot_0/odom"]]
    assert max(pitch) > 0.3
    if fmt == "mcap":
        check_mcap(p, msgs)


def check_pose_arrays(msgs: dict, traj: platoon.Trajectory, ns: np.ndarray) -> None:
    """Beyond robot_topics: one PoseArray per row holding every robot, as the odometry would."""
    n, rows = traj.n_robots, len(traj)
    arrays = check_rows(msgs, "/platoon/poses", ns)
    for k, m in enumerate(arrays):
        assert m.header.frame_id == "odom" and len(m.poses) == n
        pos = np.array([vec(p.position) for p in m.poses])
        q = np.array([quat(p.orientation) for p in m.poses])
        if traj.pose is not None:
            np.testing.assert_array_equal(pos[:, :2], traj.pose[k, :, :2])
            th = traj.pose[k, :, 2]
            np.testing.assert_array_equal(q[:, 2], np.sin(th / 2))
            np.testing.assert_array_equal(q[:, 3], np.cos(th / 2))
        else:
            np.testing.assert_array_equal(pos[:, : traj.dim], traj.x[k])
            sign = math.copysign(1.0, traj.scenario.control.speed)
            d = traj.scenario.path.eval(np.asarray(traj.w[k]))[1]
            yaw = np.arctan2(sign * d[:, 1], sign * d[:, 0])
            np.testing.assert_allclose(q[:, 2], np.sin(yaw / 2), atol=1e-14)
            np.testing.assert_allclose(q[:, 3], np.cos(yaw / 2), atol=1e-14)
        assert not pos[:, 2].any() and not q[:, :2].any()
    assert rows == len(arrays)


@pytest.mark.parametrize("fmt", FORMATS)
def test_ten_thousand_robots_go_to_one_pose_array_per_row(big, tmp_path, fmt):
    p = export(big, tmp_path, fmt)
    msgs, _ = read_bag(p, fmt)
    assert set(msgs) == {
        "/path",
        "/platoon/poses",
        "/platoon/w",
        "/platoon/repulsion",
        "/platoon/w_star",
    }
    ns = ns_of(big.t)
    check_pose_arrays(msgs, big, ns)
    check_platoon_topics(msgs, big, ns)
    check_path(msgs, big, int(ns[0]))
    if fmt == "mcap":
        check_mcap(p, msgs)


@pytest.mark.parametrize("fmt", ["mcap", "rosbag1"])
def test_robot_run_past_robot_topics_has_pose_arrays_of_poses_and_goals(robots3, tmp_path, fmt):
    with pytest.warns(platoon.PlatoonWarning, match="scans are left out"):
        p = export(robots3, tmp_path, fmt, robot_topics=2)
    msgs, _ = read_bag(p, fmt)
    assert set(msgs) == {
        "/path", "/platoon/poses", "/platoon/goals",
        "/platoon/w", "/platoon/repulsion", "/platoon/w_star",
    }  # fmt: skip
    ns = ns_of(robots3.t)
    check_pose_arrays(msgs, robots3, ns)
    assert robots3.goal is not None
    for k, m in enumerate(check_rows(msgs, "/platoon/goals", ns)):
        np.testing.assert_array_equal(
            [[p.position.x, p.position.y] for p in m.poses], robots3.goal[k]
        )
        assert all(quat(p.orientation).tolist() == [0, 0, 0, 1] for p in m.poses)


def test_continuous_robot_run_has_no_goal_topics(tmp_path):
    """In continuous mode ``goal`` holds the field's velocities, not goals: no goal topics."""
    d = platoon.load_scenario("reference-robots-3").to_dict()
    d["orchestration"]["mode"], d["robot"]["controller"], d["steps"] = "continuous", "field", 50
    traj = platoon.simulate(Scenario.from_dict(d), progress=False)
    msgs, _ = read_bag(export(traj, tmp_path, "mcap"), "mcap")
    assert not [t for t in msgs if t.endswith("goal") or t.endswith("goals")]
    for i in range(3):
        check_rows(msgs, f"/robot_{i}/odom", ns_of(traj.t))


def test_open_path_is_sampled_over_the_run_s_w_and_w_star(tmp_path):
    d = platoon.load_scenario("reference-circle-3").to_dict()
    d["path"], d["steps"] = {"type": "line", "point": [0.0, 0.0], "direction": [1.0, 0.5]}, 50
    traj = platoon.simulate(Scenario.from_dict(d), progress=False)
    assert traj.period is None
    msgs, _ = read_bag(export(traj, tmp_path, "rosbag1"), "rosbag1")
    [(_, path)] = msgs["/path"]
    lo = min(traj.w.min(), traj.w_star.min())
    hi = max(traj.w.max(), traj.w_star.max())
    f = traj.scenario.path.eval(np.linspace(lo, hi, 2000))[0]
    np.testing.assert_array_equal([[p.pose.position.x, p.pose.position.y] for p in path.poses], f)


def test_epoch_shifts_every_stamp(robots3, tmp_path):
    p = export(robots3, tmp_path, "mcap", epoch=1_700_000_000.0)
    msgs, _ = read_bag(p, "mcap")
    ns = ns_of(robots3.t, 1_700_000_000.0)
    check_robot_mode(msgs, robots3, ns)
    check_platoon_topics(msgs, robots3, ns)


def test_export_memory_does_not_grow_with_the_run(tmp_path):
    """Streaming: ten times the rows, about the same peak of Python and numpy allocations."""
    peaks = []
    small = platoon.simulate(_big(1_000, 2, 1), progress=False)
    small.export(tmp_path / "warm.mcap")  # imports and type stores, outside the measurement
    for steps in (200, 2000):
        traj = platoon.simulate(_big(1_000, steps, 2), progress=False)
        tracemalloc.start()
        traj.export(tmp_path / f"{steps}.mcap", "mcap")
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    # 1001 rows of 1000 poses are 60 MB of messages; the peak is a few blocks of rows (and
    # grows only by the writers' chunk indexes, some bytes a row).
    assert peaks[1] < 1.2 * peaks[0] + (512 << 10), peaks
    assert peaks[1] < 20e6, peaks


def test_an_existing_bag_is_replaced_and_a_failed_export_leaves_nothing(circle3, tmp_path):
    for fmt in FORMATS:
        p = export(circle3, tmp_path, fmt)
        again = export(circle3, tmp_path, fmt)
        assert again == p
        msgs, _ = read_bag(p, fmt)
        assert len(msgs["/tf"]) == len(circle3)
    with pytest.raises(platoon.ConfigError, match="robot_topics"):
        circle3.export(tmp_path / "x.mcap", robot_topics=-1)
    with pytest.raises(platoon.ConfigError, match="format"):
        circle3.export(tmp_path / "x.mcap", "bag3")
    assert not (tmp_path / "x.mcap").exists()


def test_a_full_disk_leaves_no_half_bag(small_disk):
    """2 MiB of room for 2.6 MB of 1081-beam scans: the error names the file, nothing stays."""
    d = platoon.load_scenario("reference-robots-3").to_dict()
    d["laser"]["record_scan_every"] = 1
    d["steps"] = 2000
    traj = platoon.simulate(Scenario.from_dict(d), progress=False)
    with pytest.raises(platoon.PlatoonError, match=r"cannot write .*No space left on device"):
        traj.export(small_disk / "run.mcap")
    assert list(small_disk.iterdir()) == []


# --------------------------------------------------------------------------- the command


@pytest.fixture
def run_dir(circle3, tmp_path) -> Path:
    d = tmp_path / "run"
    circle3.save(d)
    return d


def test_cli_export_writes_each_format_to_its_default_path(run_dir, capsys):
    name = "reference-circle-3"
    for fmt, where in (
        ("mcap", run_dir / f"{name}.mcap"),
        ("rosbag2", run_dir / f"{name}-rosbag2"),
        ("rosbag1", run_dir / f"{name}.bag"),
    ):
        assert main(["export", str(run_dir), "--format", fmt]) == 0
        out = capsys.readouterr()
        assert out.out.startswith(f"wrote {where} (")
        msgs, _ = read_bag(where, fmt)
        assert len(msgs["/robot_2/odom"]) == 121
    assert main(["export", str(run_dir), "--out", str(run_dir / "sub" / "b.mcap")]) == 0
    assert (run_dir / "sub" / "b.mcap").is_file()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["export"], "platoon: error: RUN_DIR: is required"),
        (["export", "{run}", "--format", "bag3"], "platoon: error: --format: must be one of mcap"),
        (["export", "{run}", "--out", "{run}"], "exists and is not a file"),
        (["export", "{run}", "--format", "rosbag2", "--out", "{run}"], "is not a rosbag2 folder"),
        (["export", "{run}", "--out", "{run}/scenario.toml/x.mcap"], "is not a directory"),
        (["export", "{run}/nothing"], "not a platoon run directory"),
        (["export", "{run}", "--robot-topics", "-1"], "--robot-topics: must be >= 0"),
    ],
)
def test_cli_export_bad_arguments_are_one_line_and_status_2(run_dir, capsys, argv, message):
    before = sorted(p.name for p in run_dir.iterdir())
    assert main([a.replace("{run}", str(run_dir)) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert sorted(p.name for p in run_dir.iterdir()) == before


def test_cli_export_without_the_ros_extra_says_what_to_install(run_dir):
    code = (
        "import sys; sys.modules['rosbags'] = None\n"
        "from platoon.cli import main\n"
        f"sys.exit(main(['export', {str(run_dir)!r}]))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 2
    assert proc.stderr == (
        "platoon: error: export: needs the ros extra (rosbags): pip install 'platoon[ros]'\n"
    )
