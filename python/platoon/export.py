"""A run as a ROS bag for Foxglove, RViz and ``ros2 bag play``: ROS 2 (MCAP or sqlite3) or ROS 1.

The bag is written row by row as the arrays are read (a streamed run's memory-mapped frames
included): no message outlives its row, so memory stays flat whatever the run's length.

Topics (frame ``odom`` is the world; robots are ``robot_0`` ... ``robot_{N-1}``):

- up to ``robot_topics`` robots (default 100), per robot and row: ``/robot_i/odom``
  (``nav_msgs/Odometry``: pose, and twist in the robot's frame), ``/robot_i/goal``
  (``geometry_msgs/PoseStamped``, robot runs with goals), ``/robot_i/scan``
  (``sensor_msgs/LaserScan``, when scans were recorded, in frame ``robot_i/laser``); ``/tf``
  (``tf2_msgs/TFMessage``: odom -> robot_i/base_link for every robot, one message per row) and,
  with scans, ``/tf_static`` once (robot_i/base_link -> robot_i/laser, the laser's mount);
- beyond that many robots: ``/platoon/poses`` (``geometry_msgs/PoseArray``, every robot in one
  message per row) and ``/platoon/goals`` (a PoseArray, robot runs with goals); no per-robot
  topics and no scans (a :class:`platoon.PlatoonWarning` says so when scans were recorded);
- always: ``/path`` (``nav_msgs/Path``, once: f(w) sampled over one period, or over the range
  of w and w* of the run on an open path), ``/platoon/w`` and ``/platoon/repulsion``
  (``std_msgs/Float64MultiArray``, one entry per robot), ``/platoon/w_star``
  (``std_msgs/Float64``).

Stamps: header stamps and bag times are ``epoch + t`` (default epoch 0: a row's stamp is its
simulation time, ``round(t * 1e9)`` ns). Robot runs: poses from ``pose``, twist (v, 0, 0),
(0, 0, omega) from ``cmd``. Point-robot runs: the heading is the path's tangent ``f'(w)`` in the
direction of travel (the sign of the target's speed), as a full orientation in 3-D (yaw and
pitch, no roll); twist from forward differences of ``x`` and of the orientation between a row
and the next (the last row repeats the one before), in the robot's frame.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .errors import ConfigError, PlatoonError, PlatoonWarning
from .trajectory import write_error

if TYPE_CHECKING:
    from .trajectory import Trajectory

#: The formats: a ROS 2 bag as one MCAP file, a ROS 2 bag folder (sqlite3), a ROS 1 .bag file.
FORMATS = ("mcap", "rosbag2", "rosbag1")
#: Platoons up to this many robots get per-robot topics; larger ones one PoseArray per row.
ROBOT_TOPICS = 100
#: Points of the /path message.
PATH_SAMPLES = 2000
#: The world frame.
FRAME = "odom"
#: rosbag2 metadata version written (8: read by ROS 2 Iron and later, and by rosbags).
ROSBAG2_VERSION: Literal[8] = 8
#: Robot-rows read and converted at once; bounds the memory of the conversion.
BLOCK_ROBOT_ROWS = 1 << 14
#: A run's stamps must fit ROS time (ROS 2: int32 seconds).
MAX_SECONDS = 2.0**31 - 1
ROS_EXTRA = "pip install 'platoon[ros]'"

_SUFFIX = {"mcap": ".mcap", "rosbag2": "", "rosbag1": ".bag"}
# tf2_msgs is not in rosbags' ROS 1 type store; its definition (md5 94810edda583a504dfda3829e70d7eec).
_TF_MESSAGE_ROS1 = "geometry_msgs/TransformStamped[] transforms"


def default_out(run_dir: str | Path, name: str, format: str) -> Path:
    """Where ``platoon export`` writes by default: ``RUN_DIR/NAME.mcap``, ``RUN_DIR/NAME-rosbag2/``
    or ``RUN_DIR/NAME.bag``."""
    _check_format(format)
    tail = "-rosbag2" if format == "rosbag2" else _SUFFIX[format]
    return Path(run_dir) / f"{name}{tail}"


def require_rosbags() -> None:
    """Raises :class:`platoon.ConfigError` with the install line when the ``ros`` extra is
    missing."""
    try:
        for module in ("rosbags.rosbag1", "rosbags.rosbag2", "rosbags.typesys"):
            importlib.import_module(module)
    except ImportError:
        raise ConfigError("export", f"needs the ros extra (rosbags): {ROS_EXTRA}") from None


def export(
    traj: Trajectory,
    path: str | Path,
    *,
    format: str = "mcap",
    robot_topics: int = ROBOT_TOPICS,
    epoch: float = 0.0,
    path_samples: int = PATH_SAMPLES,
    field: str = "path",
) -> Path:
    """Writes ``traj`` to ``path`` as a ROS bag (``format``: ``"mcap"`` file, ``"rosbag2"``
    folder with sqlite3 storage, ``"rosbag1"`` file), streaming row by row; see the module's
    docstring for the topics. An existing file (a rosbag2 folder) at ``path`` is replaced once
    the new one is complete; a failed write leaves nothing. ``field`` names ``path`` in errors.
    Returns ``path``."""
    _check_format(format)
    if not isinstance(robot_topics, int) or isinstance(robot_topics, bool) or robot_topics < 0:
        raise ConfigError("robot_topics", f"must be an integer >= 0, got {robot_topics!r}")
    if not isinstance(path_samples, int) or isinstance(path_samples, bool) or path_samples < 2:
        raise ConfigError("path_samples", f"must be an integer >= 2, got {path_samples!r}")
    t_end = float(traj.t[-1]) if len(traj) else 0.0
    if not (isinstance(epoch, int | float) and epoch >= 0 and epoch + t_end <= MAX_SECONDS):
        raise ConfigError(
            "epoch", f"must be >= 0 s with epoch + t <= {MAX_SECONDS:g} s, got {epoch!r}"
        )
    require_rosbags()
    out = Path(path)
    check_out(out, format, field)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent))
    except OSError as e:
        raise ConfigError(field, f"cannot write into {out.parent}: {e.strerror or e}") from None
    try:
        bag = tmp / (out.stem if format == "mcap" else out.name)
        with _Sink(format, bag) as sink:
            _write(sink, traj, robot_topics, round(epoch * 1e9), path_samples)
        if format == "mcap":
            os.replace(bag / f"{bag.name}.mcap", out)
        elif format == "rosbag1":
            os.replace(bag, out)
        else:
            if out.exists():
                out.rename(tmp / ".replaced")
            bag.rename(out)
    except OSError as e:
        raise PlatoonError(str(write_error(out, e))) from e
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _check_format(format: str) -> None:
    if format not in FORMATS:
        raise ConfigError("format", f"must be one of {', '.join(FORMATS)}, got {format!r}")


def check_out(out: Path, format: str, field: str) -> None:
    """Raises :class:`platoon.ConfigError` (naming ``field``) unless ``out`` is free or is
    what an export replaces: a file, or for ``rosbag2`` a rosbag2 folder; and unless the
    nearest existing folder above it is a folder (where the missing ones will be made)."""
    if format == "rosbag2":
        if out.exists() and not _is_rosbag2(out):
            raise ConfigError(field, f"{out} exists and is not a rosbag2 folder")
    elif out.exists() and not out.is_file():
        raise ConfigError(field, f"{out} exists and is not a file")
    above = out.absolute().parent
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise ConfigError(field, f"cannot write {out}: {above} is not a directory")


def _is_rosbag2(d: Path) -> bool:
    """A folder holding metadata.yaml and no folders: what a rosbag2 writer leaves."""
    try:
        entries = list(d.iterdir()) if d.is_dir() else None
    except OSError:
        return False
    if entries is None or not (d / "metadata.yaml").is_file():
        return False
    return all(e.is_file() for e in entries)


# --------------------------------------------------------------------------- writers


class _Sink:
    """One bag being written: connections, message construction and serialization for ROS 2
    (CDR, rosbags' Humble type store) or ROS 1 (rosbags' Noetic store, plus tf2_msgs)."""

    def __init__(self, format: str, path: Path) -> None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.ros1 = format == "rosbag1"
        if self.ros1:
            from rosbags.rosbag1 import Writer as Writer1

            self.store = get_typestore(Stores.ROS1_NOETIC)
            self.store.register(get_types_from_msg(_TF_MESSAGE_ROS1, "tf2_msgs/msg/TFMessage"))
            self.writer: Any = Writer1(path)
            self._serialize = self.store.serialize_ros1
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            self.store = get_typestore(Stores.ROS2_HUMBLE)
            plugin = StoragePlugin.MCAP if format == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer2(path, version=ROSBAG2_VERSION, storage_plugin=plugin)
            self._serialize = self.store.serialize_cdr
        self.T = self.store.types
        self.messages = 0

    def __enter__(self) -> _Sink:
        self.writer.open()
        return self

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        if kind is None:
            self.writer.close()
        else:
            with contextlib.suppress(Exception):
                self.writer.abort()

    def topic(self, name: str, msgtype: str, *, latched: bool = False) -> Any:
        """A connection; ``latched`` ones (sent once) are latched in ROS 1 and transient-local
        in ROS 2, so that a player's late subscribers still get them."""
        if self.ros1:
            return self.writer.add_connection(
                name, msgtype, typestore=self.store, latching=1 if latched else None
            )
        qos = _transient_local() if latched else ()
        return self.writer.add_connection(
            name, msgtype, typestore=self.store, offered_qos_profiles=qos
        )

    def write(self, conn: Any, ns: int, msg: Any) -> None:
        """Serializes ``msg`` and writes it at bag time ``ns``."""
        self.writer.write(conn, ns, self._serialize(msg, msg.__msgtype__))
        self.messages += 1

    def write_bytes(self, conn: Any, ns: int, data: bytes) -> None:
        """Writes an already serialized message at bag time ``ns``."""
        self.writer.write(conn, ns, data)
        self.messages += 1

    def serialize(self, msg: Any) -> bytes:
        """The message's bytes in this bag's serialization."""
        return bytes(self._serialize(msg, msg.__msgtype__))

    def header(self, ns: int, frame: str, seq: int) -> Any:
        """A std_msgs/Header at ``ns`` (ROS 1's carries ``seq``)."""
        stamp = self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def pose(self, p: list[float], q: list[float]) -> Any:
        """A geometry_msgs/Pose at position ``p`` (3) with orientation ``q`` (x, y, z, w)."""
        return self.T["geometry_msgs/msg/Pose"](
            position=self.T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def transform(self, header: Any, child: str, p: list[float], q: list[float]) -> Any:
        """A geometry_msgs/TransformStamped from ``header.frame_id`` to ``child``."""
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=header,
            child_frame_id=child,
            transform=self.T["geometry_msgs/msg/Transform"](
                translation=self.T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                rotation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )

    def vector(self, v: list[float]) -> Any:
        """A geometry_msgs/Vector3."""
        return self.T["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])


def _transient_local() -> list[Any]:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return [
        Qos(
            QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
            zero, zero, QosLiveliness.AUTOMATIC, zero, False,
        )
    ]  # fmt: skip


class _PoseArrayPacker:
    """geometry_msgs/PoseArray bytes for many poses at once: rosbags serializes the header and
    one pose, and the poses' float64s (x, y, z, qx, qy, qz, qw each, contiguous in both CDR and
    ROS 1) are spliced in from numpy, some hundred times faster than 10^4 Pose objects."""

    POSE_BYTES = 7 * 8

    def __init__(self, sink: _Sink) -> None:
        self.sink = sink
        self.zero = sink.pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
        # The count field: where one pose and two poses differ before the poses begin.
        header = sink.header(0, FRAME, 0)
        one, two = (self._template(header, n) for n in (1, 2))
        self.start = len(one) - self.POSE_BYTES
        diff = [i for i in range(self.start) if one[i] != two[i]]
        if len(diff) != 1 or one[diff[0]] != 1 or len(two) != len(one) + self.POSE_BYTES:
            raise AssertionError("unexpected PoseArray layout")  # a rosbags change; tested
        self.count = diff[0]

    def _template(self, header: Any, n: int) -> bytes:
        msg = self.sink.T["geometry_msgs/msg/PoseArray"](header=header, poses=[self.zero] * n)
        return self.sink.serialize(msg)

    def pack(self, header: Any, poses: np.ndarray) -> bytes:
        """The message for ``poses`` (N, 7) float64 under ``header``."""
        prefix = bytearray(self._template(header, 1)[: self.start])
        prefix[self.count : self.count + 4] = len(poses).to_bytes(4, "little")
        return bytes(prefix) + np.ascontiguousarray(poses, dtype="<f8").tobytes()


# --------------------------------------------------------------------------- kinematics


def yaw_pitch_quaternion(yaw: np.ndarray, pitch: np.ndarray | float = 0.0) -> np.ndarray:
    """Quaternions (..., 4) as x, y, z, w of the rotation Rz(yaw) Ry(pitch): the body's x axis
    along (cos pitch cos yaw, cos pitch sin yaw, -sin pitch)."""
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    cp, sp = np.cos(0.5 * np.asarray(pitch)), np.sin(0.5 * np.asarray(pitch))
    return np.stack(np.broadcast_arrays(-sy * sp, cy * sp, sy * cp, cy * cp), axis=-1)


def tangent_quaternion(tangent: np.ndarray) -> np.ndarray:
    """The orientation (..., 4) whose x axis points along ``tangent`` (..., 2 or 3), no roll."""
    yaw = np.arctan2(tangent[..., 1], tangent[..., 0])
    if tangent.shape[-1] < 3:
        return yaw_pitch_quaternion(yaw)
    pitch = np.arctan2(-tangent[..., 2], np.hypot(tangent[..., 0], tangent[..., 1]))
    return yaw_pitch_quaternion(yaw, pitch)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (np.cross moves axes about and is several times slower)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotate(q: np.ndarray, v: np.ndarray, *, inverse: bool = False) -> np.ndarray:
    """``v`` (..., 3) rotated by the unit quaternions ``q`` (..., 4) (by their inverse)."""
    u = -q[..., :3] if inverse else q[..., :3]
    t = 2.0 * _cross(u, v)
    return v + q[..., 3:4] * t + _cross(u, t)


def _angular_velocity(q0: np.ndarray, q1: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """The constant body-frame angular velocity that turns ``q0`` into ``q1`` in ``dt``."""
    # q_rel = conj(q0) q1, the rotation from one frame to the next in the first one's axes.
    w0, v0, w1, v1 = q0[..., 3:4], -q0[..., :3], q1[..., 3:4], q1[..., :3]
    w = w0 * w1 - np.sum(v0 * v1, axis=-1, keepdims=True)
    v = w0 * v1 + w1 * v0 + _cross(v0, v1)
    v = np.where(w < 0, -v, v)  # the short way round
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, np.abs(w))
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(s > 0, v / s, 0.0)
    return axis * angle / dt[..., None]


@dataclass
class _Block:
    """Rows ``a`` to ``a + len(ns) - 1`` as the messages need them."""

    a: int
    ns: np.ndarray  # (R,) int64 stamps
    pos: np.ndarray  # (R, N, 3)
    quat: np.ndarray  # (R, N, 4)
    linear: np.ndarray  # (R, N, 3), robot frame
    angular: np.ndarray  # (R, N, 3), robot frame
    w: np.ndarray  # (R, N)
    w_star: np.ndarray  # (R,)
    repulsion: np.ndarray  # (R, N)
    goal: np.ndarray | None  # (R, N, 2)


def stamps(t: np.ndarray, epoch_ns: int = 0) -> np.ndarray:
    """Bag times (int64 ns) of the times ``t`` (s): ``epoch_ns + round(t * 1e9)``."""
    return epoch_ns + np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def _blocks(traj: Trajectory, epoch_ns: int, goals: bool, twists: bool) -> Iterator[_Block]:
    """The run's rows, a block at a time, with poses, orientations and (``twists``; zeros
    otherwise) twists computed."""
    rows, n = len(traj), traj.n_robots
    per = max(1, BLOCK_ROBOT_ROWS // max(n, 1))
    sign = -1.0 if traj.scenario.control.speed < 0 else 1.0
    for a in range(0, rows, per):
        b = min(a + per, rows)
        r = b - a
        pos = np.zeros((r, n, 3))
        linear, angular = np.zeros((r, n, 3)), np.zeros((r, n, 3))
        if traj.pose is not None and traj.cmd is not None:
            pose = np.asarray(traj.pose[a:b], dtype=np.float64)
            pos[..., :2] = pose[..., :2]
            quat = yaw_pitch_quaternion(pose[..., 2])
            cmd = np.asarray(traj.cmd[a:b], dtype=np.float64)
            linear[..., 0], angular[..., 2] = cmd[..., 0], cmd[..., 1]
        else:
            # Rows lo..hi-1 hold every pair of consecutive rows the block's twists use.
            lo, hi = (max(a - 1, 0), min(b + 1, rows)) if twists else (a, b)
            x = np.asarray(traj.x[lo:hi], dtype=np.float64)
            w = np.asarray(traj.w[lo:hi], dtype=np.float64)
            tangent = sign * traj.scenario.path.eval(w.ravel())[1].reshape(*w.shape, -1)
            q = tangent_quaternion(tangent)
            pos[..., : traj.dim] = x[a - lo : b - lo]
            quat = q[a - lo : b - lo]
            if twists and hi - lo >= 2:
                dt = np.diff(np.asarray(traj.t[lo:hi], dtype=np.float64))[:, None]
                x3 = np.zeros((*x.shape[:2], 3))
                x3[..., : traj.dim] = x
                world = (x3[1:] - x3[:-1]) / dt[..., None]
                spin = _angular_velocity(q[:-1], q[1:], np.broadcast_to(dt, w[1:].shape))
                # Row k uses the pair (k, k+1); the run's last row the pair before it.
                pair = np.minimum(np.arange(a, b), rows - 2) - lo
                linear = rotate(quat, world[pair], inverse=True)
                angular = spin[pair]
        yield _Block(
            a=a,
            ns=stamps(traj.t[a:b], epoch_ns),
            pos=pos,
            quat=quat,
            linear=linear,
            angular=angular,
            w=np.asarray(traj.w[a:b], dtype=np.float64),
            w_star=np.asarray(traj.w_star[a:b], dtype=np.float64),
            repulsion=np.asarray(traj.repulsion[a:b], dtype=np.float64),
            goal=np.asarray(traj.goal[a:b], dtype=np.float64)
            if goals and traj.goal is not None
            else None,
        )


def path_samples_w(traj: Trajectory, samples: int = PATH_SAMPLES) -> np.ndarray:
    """The w at which /path samples the path: one period from 0 (closed paths), or the range
    of the run's w and w* (open paths)."""
    period = traj.period
    if period is not None:
        return np.linspace(0.0, period, samples)
    lo, hi = math.inf, -math.inf
    step = max(1, BLOCK_ROBOT_ROWS // max(traj.n_robots, 1))
    for a in range(0, len(traj), step):
        for arr in (traj.w[a : a + step], traj.w_star[a : a + step]):
            finite = np.asarray(arr)[np.isfinite(arr)]
            if finite.size:
                lo, hi = min(lo, float(finite.min())), max(hi, float(finite.max()))
    if not math.isfinite(lo):
        lo = hi = 0.0
    return np.linspace(lo, hi, samples)


# --------------------------------------------------------------------------- the bag


def _write(sink: _Sink, traj: Trajectory, robot_topics: int, epoch_ns: int, samples: int) -> None:
    n, rows = traj.n_robots, len(traj)
    if rows == 0:
        return
    per_robot = n <= robot_topics
    mode = traj.scenario.robot_mode
    goals = traj.goal is not None and mode is not None and mode.orchestration.mode == "goal_barrier"
    laser = mode.laser if mode is not None else None
    scans = traj.scan is not None and traj.scan_t is not None and laser is not None
    if scans and not per_robot:
        warnings.warn(
            f"export: {n} robots are more than robot_topics = {robot_topics}: "
            "their scans are left out of the bag",
            PlatoonWarning,
            stacklevel=3,
        )
        scans = False
    T = sink.T
    ns0 = int(stamps(traj.t[:1], epoch_ns)[0])
    names = [f"robot_{i}" for i in range(n)]

    # Sent once, at the first row's time.
    path_conn = sink.topic("/path", "nav_msgs/msg/Path", latched=True)
    w_path = path_samples_w(traj, samples)
    f, df = traj.scenario.path.eval(w_path)
    sign = -1.0 if traj.scenario.control.speed < 0 else 1.0
    f3 = np.zeros((len(w_path), 3))
    f3[:, : traj.dim] = f
    q_path = tangent_quaternion(sign * df)
    header = sink.header(ns0, FRAME, 0)
    poses = [
        T["geometry_msgs/msg/PoseStamped"](header=header, pose=sink.pose(p, q))
        for p, q in zip(f3.tolist(), q_path.tolist(), strict=True)
    ]
    sink.write(path_conn, ns0, T["nav_msgs/msg/Path"](header=header, poses=poses))
    del poses

    if scans:
        assert laser is not None
        static = sink.topic("/tf_static", "tf2_msgs/msg/TFMessage", latched=True)
        mx, my, mtheta = laser.mount
        q_mount = yaw_pitch_quaternion(np.array(mtheta)).tolist()
        links = [
            sink.transform(
                sink.header(ns0, f"{name}/base_link", 0), f"{name}/laser", [mx, my, 0.0], q_mount
            )
            for name in names
        ]
        sink.write(static, ns0, T["tf2_msgs/msg/TFMessage"](transforms=links))
        scan_conns = [sink.topic(f"/{name}/scan", "sensor_msgs/msg/LaserScan") for name in names]
        half, count = 0.5 * laser.fov, laser.samples
        scan_fixed: dict[str, Any] = {
            "angle_min": -half,
            "angle_max": half if count > 1 else 0.0,
            "angle_increment": laser.fov / (count - 1) if count > 1 else 0.0,
            "time_increment": 0.0,
            "scan_time": 0.0,
            "range_min": laser.range_min,
            "range_max": laser.range_max,
            "intensities": np.zeros(0, dtype=np.float32),
        }
        assert traj.scan_t is not None
        scan_ns = stamps(traj.scan_t, epoch_ns)
    next_scan = 0

    def write_scans(until: int) -> None:
        nonlocal next_scan
        if not scans:
            return
        assert traj.scan is not None
        while next_scan < len(scan_ns) and scan_ns[next_scan] <= until:
            j, ns = next_scan, int(scan_ns[next_scan])
            ranges = np.asarray(traj.scan[j], dtype=np.float32)
            for i, name in enumerate(names):
                msg = T["sensor_msgs/msg/LaserScan"](
                    header=sink.header(ns, f"{name}/laser", j), ranges=ranges[i], **scan_fixed
                )
                sink.write(scan_conns[i], ns, msg)
            next_scan += 1

    if per_robot:
        tf = sink.topic("/tf", "tf2_msgs/msg/TFMessage")
        odom = [sink.topic(f"/{name}/odom", "nav_msgs/msg/Odometry") for name in names]
        goal_conns = (
            [sink.topic(f"/{name}/goal", "geometry_msgs/msg/PoseStamped") for name in names]
            if goals
            else []
        )
        covariance = np.zeros(36)
        identity = [0.0, 0.0, 0.0, 1.0]
    else:
        packer = _PoseArrayPacker(sink)
        poses_conn = sink.topic("/platoon/poses", "geometry_msgs/msg/PoseArray")
        goals_conn = sink.topic("/platoon/goals", "geometry_msgs/msg/PoseArray") if goals else None
    w_conn = sink.topic("/platoon/w", "std_msgs/msg/Float64MultiArray")
    rep_conn = sink.topic("/platoon/repulsion", "std_msgs/msg/Float64MultiArray")
    star_conn = sink.topic("/platoon/w_star", "std_msgs/msg/Float64")
    layout = T["std_msgs/msg/MultiArrayLayout"](
        dim=[T["std_msgs/msg/MultiArrayDimension"](label="robot", size=n, stride=n)],
        data_offset=0,
    )
    array = T["std_msgs/msg/Float64MultiArray"]

    # PoseArrays carry no twists: their rows skip the differences (a third of the time).
    for blk in _blocks(traj, epoch_ns, goals, twists=per_robot):
        for r in range(len(blk.ns)):
            k, ns = blk.a + r, int(blk.ns[r])
            if per_robot:
                header = sink.header(ns, FRAME, k)
                pos, quat = blk.pos[r].tolist(), blk.quat[r].tolist()
                lin, ang = blk.linear[r].tolist(), blk.angular[r].tolist()
                links = [
                    sink.transform(header, f"{name}/base_link", pos[i], quat[i])
                    for i, name in enumerate(names)
                ]
                sink.write(tf, ns, T["tf2_msgs/msg/TFMessage"](transforms=links))
                for i, name in enumerate(names):
                    msg = T["nav_msgs/msg/Odometry"](
                        header=header,
                        child_frame_id=f"{name}/base_link",
                        pose=T["geometry_msgs/msg/PoseWithCovariance"](
                            pose=sink.pose(pos[i], quat[i]), covariance=covariance
                        ),
                        twist=T["geometry_msgs/msg/TwistWithCovariance"](
                            twist=T["geometry_msgs/msg/Twist"](
                                linear=sink.vector(lin[i]), angular=sink.vector(ang[i])
                            ),
                            covariance=covariance,
                        ),
                    )
                    sink.write(odom[i], ns, msg)
                if blk.goal is not None:
                    goal = blk.goal[r].tolist()
                    for i in range(n):
                        msg = T["geometry_msgs/msg/PoseStamped"](
                            header=header, pose=sink.pose([*goal[i], 0.0], identity)
                        )
                        sink.write(goal_conns[i], ns, msg)
            else:
                header = sink.header(ns, FRAME, k)
                poses7 = np.concatenate([blk.pos[r], blk.quat[r]], axis=1)
                sink.write_bytes(poses_conn, ns, packer.pack(header, poses7))
                if blk.goal is not None and goals_conn is not None:
                    g7 = np.zeros((n, 7))
                    g7[:, :2], g7[:, 6] = blk.goal[r], 1.0
                    sink.write_bytes(goals_conn, ns, packer.pack(header, g7))
            sink.write(w_conn, ns, array(layout=layout, data=blk.w[r]))
            sink.write(rep_conn, ns, array(layout=layout, data=blk.repulsion[r]))
            sink.write(star_conn, ns, T["std_msgs/msg/Float64"](data=float(blk.w_star[r])))
            write_scans(ns)
        del blk  # before the next block is computed, so that only one is alive at a time
    write_scans(np.iinfo(np.int64).max)
