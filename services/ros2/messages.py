"""Our wire messages as ROS 2 messages (``rosbags``' Jazzy type store builds and serialises them).

Pure functions from decoded bodies to CDR payloads (with the 4-byte encapsulation header, as ROS
2 serialises them). Planar poses go into ROS's 3-D types as REP-103 says: z = 0, the yaw as a
rotation about z; the 6 × 6 covariance (x, y, z, roll, pitch, yaw) takes our 3 × 3 (x, y, yaw),
z, roll and pitch exactly known (0); a yaw that is not known (one part tag) gets the variance
:data:`UNKNOWN_VARIANCE`. The frame names are ours (``youbot/base``, ``youbot/odom``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from ..core.errors import InputError

POSE = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
UNKNOWN_VARIANCE = 1e6  # rad²: "any yaw" in a covariance that must stay a number


class Builder:
    """Builds ROS 2 messages of a ``rosbags`` type store and serialises them to CDR."""

    def __init__(self, store):
        self.store = store
        t = store.types
        self.Time, self.Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self.Point, self.Quaternion = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/Quaternion"]
        self.Vector3, self.Pose = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Pose"]
        self.PoseCov, self.PoseCovStamped = t["geometry_msgs/msg/PoseWithCovariance"], t[POSE]
        self.Twist, self.TwistCov = t["geometry_msgs/msg/Twist"], t["geometry_msgs/msg/TwistWithCovariance"]
        self.Odometry, self.Transform = t[ODOMETRY], t["geometry_msgs/msg/Transform"]
        self.TransformStamped, self.TFMessage = t["geometry_msgs/msg/TransformStamped"], t[TF]

    def header(self, stamp_ns: int, frame: str):
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self.Header(stamp=self.Time(sec=sec, nanosec=nanosec), frame_id=frame)

    def quaternion(self, yaw: float):
        return self.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))

    def pose(self, x: float, y: float, yaw: float):
        return self.Pose(position=self.Point(x=float(x), y=float(y), z=0.0), orientation=self.quaternion(yaw))

    def pose_with_covariance(self, estimate: dict, stamp_ns: int, frame: str):
        """``PoseWithCovarianceStamped`` of an ``rfc.estimate`` body with status ``ok``."""
        if estimate.get("status") != "ok":
            raise InputError(f"an estimate with status {estimate.get('status')!r} has no pose")
        yaw = estimate["yaw"]
        cov = planar_covariance(np.asarray(estimate["uncertainty"]["covariance"], float), yaw_known=yaw is not None)
        return self.PoseCovStamped(header=self.header(stamp_ns, frame), pose=self.PoseCov(
            pose=self.pose(estimate["x"], estimate["y"], 0.0 if yaw is None else yaw), covariance=cov))

    def odometry(self, odom: dict, stamp_ns: int, frame: str, child_frame: str):
        """``Odometry`` of an ``rfc.odom`` body: the pose and its covariance; the twist is not measured
        (covariance[0] = -1, ROS's "unknown")."""
        p = odom["pose"]
        cov = planar_covariance(np.asarray(odom["covariance"], float))
        twist_cov = np.zeros(36)
        twist_cov[0] = -1.0
        zero = self.Vector3(x=0.0, y=0.0, z=0.0)
        return self.Odometry(header=self.header(stamp_ns, frame), child_frame_id=child_frame,
                             pose=self.PoseCov(pose=self.pose(p["x"], p["y"], p["yaw"]), covariance=cov),
                             twist=self.TwistCov(twist=self.Twist(linear=zero, angular=zero), covariance=twist_cov))

    def transforms(self, frames: Iterable[tuple[str, str, float, float, float, int]]):
        """``TFMessage`` of ``(parent, child, x, y, yaw, stamp_ns)`` planar transforms (child in parent)."""
        out = []
        for parent, child, x, y, yaw, stamp in frames:
            out.append(self.TransformStamped(header=self.header(stamp, parent), child_frame_id=child,
                                             transform=self.Transform(translation=self.Vector3(
                                                 x=float(x), y=float(y), z=0.0), rotation=self.quaternion(yaw))))
        return self.TFMessage(transforms=out)

    def cdr(self, msg, ros_type: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, ros_type))


def planar_covariance(cov3: np.ndarray, yaw_known: bool = True) -> np.ndarray:
    """Row-major 6 × 6 (x, y, z, roll, pitch, yaw) covariance, shape (36,), from a 3 × 3 (x, y, yaw) one."""
    if cov3.shape != (3, 3):
        raise InputError(f"a planar covariance is 3 x 3, got {cov3.shape}")
    full = np.zeros((6, 6))
    idx = [0, 1, 5]
    full[np.ix_(idx, idx)] = cov3
    if not yaw_known:
        full[5, :] = full[:, 5] = 0.0
        full[5, 5] = UNKNOWN_VARIANCE
    return full.reshape(36)


def yaw_of(q) -> float:
    """Yaw of a quaternion about z (the inverse of :meth:`Builder.quaternion` for planar rotations)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
