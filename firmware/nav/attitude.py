"""Attitude from the two BNO055 orientation outputs (the paper: a simple averaging filter).

The BNO055 already fuses its gyro/accelerometer/magnetometer, so the paper averages the IMUs'
orientations.  We average *quaternions*, not Euler angles: Euler averaging breaks at the +-pi yaw
wrap and near pitch +-pi/2.  For unit quaternions the equal-weight average of Markley et al. (the
principal eigenvector of sum q q^T) reduces, for two inputs, to the normalised sum after putting
both on the same hemisphere (q and -q are one rotation): q_avg = (q1 + sign(q1.q2) q2) / |...|.
For more inputs we fold pairwise against the first one, which matches the eigenvector solution to
second order in the spread (the IMUs differ by a degree or so).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from firmware.nav.types import AttitudeEstimate, Quaternion


def normalize(q: Sequence[float]) -> Quaternion:
    """Return ``q`` scaled to unit norm; raises ``ValueError`` for a zero quaternion."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("quaternion has no direction")
    return (w / n, x / n, y / n, z / n)


def average_quaternions(quats: Sequence[Sequence[float] | None]) -> Quaternion | None:
    """Equal-weight average of the available unit quaternions (``None`` entries are skipped).

    Returns ``None`` when no quaternion is available.  The result has w >= 0.
    """
    ref: Quaternion | None = None
    sw = sx = sy = sz = 0.0
    for q in quats:
        if q is None:
            continue
        qn = normalize(q)
        if ref is None:
            ref = qn
        w, x, y, z = qn
        if w * ref[0] + x * ref[1] + y * ref[2] + z * ref[3] < 0.0:
            w, x, y, z = -w, -x, -y, -z
        sw += w
        sx += x
        sy += y
        sz += z
    if ref is None:
        return None
    out = normalize((sw, sx, sy, sz))
    if out[0] < 0.0:
        out = (-out[0], -out[1], -out[2], -out[3])
    return out


def quat_to_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """ZYX (yaw-pitch-roll) Euler angles (roll, pitch, yaw) in rad of a unit quaternion."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sp = 2.0 * (w * y - z * x)
    pitch = math.copysign(math.pi / 2.0, sp) if abs(sp) >= 1.0 else math.asin(sp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quaternion:
    """Unit quaternion (w, x, y, z) of ZYX Euler angles in rad."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_angle_rad(q1: Sequence[float], q2: Sequence[float]) -> float:
    """Rotation angle in rad (0..pi) between two orientations given as quaternions.

    Both are normalised first (BNO055 quaternions are quantised, so not exactly unit) and the
    angle of the relative rotation conj(q1) q2 is taken with atan2, which stays accurate for
    small angles where acos of the dot product does not.
    """
    aw, ax, ay, az = normalize(q1)
    bw, bx, by, bz = normalize(q2)
    rw = aw * bw + ax * bx + ay * by + az * bz
    rx = aw * bx - ax * bw - ay * bz + az * by
    ry = aw * by + ax * bz - ay * bw - az * bx
    rz = aw * bz - ax * by + ay * bx - az * bw
    return 2.0 * math.atan2(math.sqrt(rx * rx + ry * ry + rz * rz), abs(rw))


class AttitudeAverager:
    """Independent attitude loop: averages whichever IMU orientations are present each tick.

    When neither IMU reports, the last average is held and ``n_sources`` is 0.
    """

    def __init__(self) -> None:
        self._last: Quaternion | None = None

    def step(self, t_ns: int, quats: Sequence[Sequence[float] | None]) -> AttitudeEstimate:
        """Average ``quats`` (w, x, y, z each, or ``None``) at time ``t_ns``."""
        n = sum(1 for q in quats if q is not None)
        q = average_quaternions(quats) if n else None
        if q is not None:
            self._last = q
        held = self._last
        if held is None:
            return AttitudeEstimate(t_ns, None, 0.0, 0.0, 0.0, 0)
        roll, pitch, yaw = quat_to_euler(held)
        return AttitudeEstimate(t_ns, held, roll, pitch, yaw, n)
