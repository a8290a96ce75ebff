"""The arm's factory calibration, read from a UR controller's primary interface (port 30001).

ur-rtde does not read it: RTDE carries no D-H table. The primary interface sends, about ten
times a second, a *robot state* message (type 16) whose *kinematics info* sub-package
(type 5) holds each joint's calibrated D-H parameters: the nominal table plus the factory
deltas of ``calibration.conf``, big-endian::

    int32 length, uint8 type = 5,
    uint32 checksum[6], double θ[6], double a[6], double d[6], double α[6], uint32 calibration_status

(Universal Robots' client interface reference; the same layout as UR's ROS driver parses.)
:func:`read_kinematics` waits for one; :func:`calibration_from` turns it into the deltas of
:class:`~scopepilot.robot.ur_options.DHCalibration` against a nominal model.

Examples
--------
>>> import numpy as np
>>> from scopepilot.robot.ur3e import UR3e
>>> nominal = UR3e()
>>> a = nominal.a.copy(); a[1] += 0.0004                    # 0.4 mm on the upper arm
>>> msg = robot_state_message(KinematicsInfo(np.zeros(6), a, nominal.d, nominal.alpha))
>>> info = parse_robot_state(msg[5:])
>>> round(float(calibration_from(info, nominal).delta_a[1]), 6)
0.0004
"""

from __future__ import annotations

import socket
import struct
import time
from dataclasses import dataclass, field

import numpy as np

from scopepilot.robot.dh import DHRobot
from scopepilot.robot.ur_options import DHCalibration

PRIMARY_PORT = 30001
ROBOT_STATE, KINEMATICS_INFO = 16, 5
_KIN = struct.Struct(">6I24dI")  # checksums, θ, a, d, α, calibration status
#: the largest |delta| taken for a factory calibration (m, rad): UR's paired d-offsets of the
#: upper-arm joints reach centimetres; anything beyond this is a misread, not a calibration
MAX_DELTA_M, MAX_DELTA_RAD = 0.2, 0.1


class CalibrationUnavailable(RuntimeError):
    """The controller's kinematics info could not be read (why, in words)."""


@dataclass(frozen=True)
class KinematicsInfo:
    """One kinematics-info package: the calibrated D-H table (rad, m) and its status word."""

    theta: np.ndarray
    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    calibration_status: int = 0
    checksum: tuple = field(default=(0,) * 6)

    def payload(self) -> bytes:
        """The sub-package as the controller sends it."""
        table = [float(v) for row in (self.theta, self.a, self.d, self.alpha) for v in row]
        body = _KIN.pack(*[int(c) for c in self.checksum], *table, int(self.calibration_status))
        return struct.pack(">iB", 5 + len(body), KINEMATICS_INFO) + body


def robot_state_message(info: KinematicsInfo, other_packages: bytes = b"") -> bytes:
    """A primary-interface robot state message holding ``info`` (and any other sub-packages first)."""
    body = other_packages + info.payload()
    return struct.pack(">iB", 5 + len(body), ROBOT_STATE) + body


def parse_robot_state(body: bytes) -> KinematicsInfo | None:
    """The kinematics info among a robot state message's sub-packages (``body``: after its header); ``None`` without."""
    i = 0
    while i + 5 <= len(body):
        length, kind = struct.unpack_from(">iB", body, i)
        if length < 5 or i + length > len(body):
            return None  # a truncated or foreign package: stop rather than misread
        if kind == KINEMATICS_INFO and length - 5 >= _KIN.size:
            v = _KIN.unpack_from(body, i + 5)
            arr = np.array(v[6:30], float).reshape(4, 6)
            return KinematicsInfo(theta=arr[0], a=arr[1], d=arr[2], alpha=arr[3], calibration_status=int(v[30]),
                                  checksum=tuple(v[:6]))
        i += length
    return None


def read_kinematics(host: str, port: int = PRIMARY_PORT, timeout_s: float = 2.0) -> KinematicsInfo:
    """Connect to the primary interface and return the first kinematics info it sends.

    Raises :class:`CalibrationUnavailable` (with the reason) when the port refuses, nothing
    usable arrives within ``timeout_s`` (s), or the stream is malformed.
    """
    t_end = time.monotonic() + timeout_s
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as err:
        raise CalibrationUnavailable(f"the primary interface {host}:{port} refused ({err})") from None
    try:
        buf = b""
        while time.monotonic() < t_end:
            sock.settimeout(max(0.01, t_end - time.monotonic()))
            try:
                chunk = sock.recv(65536)
            except OSError:
                break
            if not chunk:
                break
            buf += chunk
            while len(buf) >= 5:
                length, kind = struct.unpack_from(">iB", buf)
                if length < 5 or length > 1 << 20:
                    raise CalibrationUnavailable(f"the primary interface {host}:{port} sent a malformed message")
                if len(buf) < length:
                    break
                message, buf = buf[:length], buf[length:]
                if kind == ROBOT_STATE:
                    info = parse_robot_state(message[5:])
                    if info is not None:
                        return info
        raise CalibrationUnavailable(f"no kinematics info from {host}:{port} within {timeout_s} s")
    finally:
        sock.close()


def calibration_from(info: KinematicsInfo, nominal: DHRobot) -> DHCalibration:
    """The deltas of ``info`` against the nominal table (UR's nominal θ offsets are zero).

    Raises :class:`CalibrationUnavailable` when a value is not finite or a delta is too large
    to be a factory calibration (``MAX_DELTA_M``, ``MAX_DELTA_RAD``): another arm's table.
    """
    da, dd = info.a - nominal.a, info.d - nominal.d
    dalpha, dtheta = info.alpha - nominal.alpha, info.theta - nominal.offset
    values = np.concatenate([da, dd, dalpha, dtheta])
    if not np.all(np.isfinite(values)):
        raise CalibrationUnavailable("the controller's kinematics info holds a value that is not finite")
    lengths, angles = np.abs(np.concatenate([da, dd])), np.abs(np.concatenate([dalpha, dtheta]))
    if lengths.max() > MAX_DELTA_M or angles.max() > MAX_DELTA_RAD:
        raise CalibrationUnavailable(f"the controller's D-H table is not a calibration of {nominal.name} "
                                     f"(deltas up to {np.max(np.abs(values)):.3g}): is backend.robot the arm's model?")
    return DHCalibration(delta_a=tuple(da), delta_d=tuple(dd), delta_alpha=tuple(dalpha), delta_theta=tuple(dtheta))


__all__ = ["PRIMARY_PORT", "KinematicsInfo", "CalibrationUnavailable", "robot_state_message", "parse_robot_state",
           "read_kinematics", "calibration_from"]
