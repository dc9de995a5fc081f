"""Readable numbers: orientations as roll/pitch/yaw and axis-angle (degrees), lengths in mm,
times relative to t = 0. Plain Python, no viser.

Roll/pitch/yaw are the extrinsic x-y-z angles (ROS's convention):
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. Axis-angle is the rotation ``angle`` (0..180°) about
the unit ``axis``; quaternions are scalar first ``[w, x, y, z]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from qgmm import quaternion as quat

Array = NDArray[np.float64]


def rpy_deg(wxyz: Array) -> Array:
    """Roll, pitch, yaw in degrees, ``(..., 3)``, of quaternions ``(..., 4)``."""
    q = np.asarray(wxyz, dtype=float)
    flat = q.reshape(-1, 4)
    out = Rotation.from_quat(flat[:, [1, 2, 3, 0]]).as_euler("xyz", degrees=True)
    return out.reshape(q.shape[:-1] + (3,))


def wxyz_from_rpy_deg(rpy: Array) -> Array:
    """Canonical quaternions ``(..., 4)`` of roll, pitch, yaw in degrees ``(..., 3)`` (the
    inverse of :func:`rpy_deg`)."""
    a = np.asarray(rpy, dtype=float)
    flat = a.reshape(-1, 3)
    xyzw = Rotation.from_euler("xyz", flat, degrees=True).as_quat()
    return quat.canonical(xyzw[:, [3, 0, 1, 2]]).reshape(a.shape[:-1] + (4,))


def axis_angle_deg(wxyz: Array) -> tuple[Array, float]:
    """``(unit axis (3,), angle in degrees 0..180)`` of one quaternion (q and -q agree)."""
    q = quat.canonical(np.asarray(wxyz, dtype=float).reshape(4))
    rotvec = quat.to_rotvec(q)
    angle = float(np.linalg.norm(rotvec))
    axis = rotvec / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
    return axis, float(np.degrees(angle))


def orientation_text(wxyz: Array) -> str:
    """``roll 10.0°, pitch -5.0°, yaw 90.0° · 90.6° about (0.10, -0.05, 0.99) · q [...]``."""
    r, p, y = rpy_deg(wxyz)
    axis, angle = axis_angle_deg(wxyz)
    q = quat.canonical(np.asarray(wxyz, float))
    return (f"roll {r:.1f}°, pitch {p:.1f}°, yaw {y:.1f}° · {angle:.1f}° about "
            f"({axis[0]:.2f}, {axis[1]:.2f}, {axis[2]:.2f}) · "
            f"q [w, x, y, z] [{', '.join(f'{v:.3f}' for v in q)}]")


def position_text(p: Array) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in np.asarray(p, float)) + ") m"


def time_text(t: float, origin: float | None = None) -> str:
    """``t = 12.345 s`` (relative to t = 0, which is ``origin`` in absolute seconds)."""
    return f"t = {float(t):.3f} s" + ("" if origin is None else " after t = 0")


def orientation_lines(wxyz: Array) -> list[str]:
    """Markdown list items: roll/pitch/yaw, axis-angle and the quaternion."""
    r, p, y = rpy_deg(wxyz)
    axis, angle = axis_angle_deg(wxyz)
    q = quat.canonical(np.asarray(wxyz, float))
    return [f"- Roll, pitch, yaw: {r:.1f}°, {p:.1f}°, {y:.1f}°",
            f"- Axis-angle: {angle:.1f}° about ({axis[0]:.3f}, {axis[1]:.3f}, {axis[2]:.3f})",
            "- Quaternion [w, x, y, z]: [" + ", ".join(f"{v:.3f}" for v in q) + "]"]
