"""Regenerate the bundled pose datasets in ``assets/datasets/`` (deterministic, seeded).

    python assets/make_datasets.py            # all three
    python assets/make_datasets.py full_turn  # one of: full_turn demos reachable

- ``full_turn.csv``: docs/model.md#experiment-rotation. ``t`` uniform in [0, 2π), the
  orientation ``R_z(t)`` perturbed by a world-frame rotation vector with
  independent N(0, (2°)²) components, quaternions taken from the noisy rotation
  matrices (so ``w >= 0`` as a sensor reports them). N = 1000. No position.
- ``demos.csv``: 8 demonstrated point-to-point hand motions (pick above a
  table, carry over an obstacle, place), 100 samples each at 50 Hz (t = 0 to
  1.98 s). Positions follow a minimum-jerk profile from a start near
  (0.40, -0.30, 0.30) m to a goal near (0.55, 0.25, 0.12) m, lifted on the way
  by an arc of 8-14 cm and swayed sideways by up to 3 cm; the gripper points
  down and turns by 90° (± 8°) about the vertical while tilting up to 20° about
  the direction of travel in the middle of the motion. Noise: 1 mm, 0.5°.
- ``panda_reachable.npz``: 50 000 poses of the bundled Panda's TCP
  (``panda_hand_tcp``) at joint vectors drawn uniformly within the joint
  limits. The joint vectors are rounded to float32 (stored as float32, exact
  in float64) and the poses computed from the rounded values, so the file
  stays under 4 MB and ``fk(joints)`` reproduces the poses exactly.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from qgmm import quaternion as quat
from qgmm.data import PoseData, save_poses
from qgmm.robot import Robot

HERE = Path(__file__).resolve().parent
OUT = HERE / "datasets"


def full_turn(n: int = 1000, noise_deg: float = 2.0, seed: int = 0) -> PoseData:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
    clean = quat.from_rotvec(np.stack([np.zeros(n), np.zeros(n), t], axis=1))
    noise = rng.normal(scale=np.deg2rad(noise_deg), size=(n, 3))
    noisy = quat.multiply(quat.from_rotvec(noise), clean)  # world-frame perturbation
    q = quat.from_matrix(quat.to_matrix(noisy))            # as a sensor reports it: w >= 0
    return PoseData(quaternions=q, time=t, name="full_turn")


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def demos(n_demos: int = 8, n_samples: int = 100, rate_hz: float = 50.0,
          seed: int = 1) -> PoseData:
    rng = np.random.default_rng(seed)
    t = np.arange(n_samples) / rate_hz
    s = _min_jerk(t / t[-1])
    down = np.array([0.0, 1.0, 0.0, 0.0])  # gripper z axis pointing down (180° about x)
    positions, quaternions, times, labels = [], [], [], []
    for k in range(n_demos):
        start = np.array([0.40, -0.30, 0.30]) + rng.normal(scale=0.03, size=3)
        goal = np.array([0.55, 0.25, 0.12]) + rng.normal(scale=0.01, size=3)
        travel = goal - start
        side = np.cross([0.0, 0.0, 1.0], travel)
        side /= np.linalg.norm(side)
        bump = np.sin(np.pi * s)
        lift = rng.uniform(0.08, 0.14)
        sway = rng.uniform(-0.03, 0.03)
        p = start + s[:, None] * travel + bump[:, None] * (lift * np.array([0, 0, 1.0])
                                                            + sway * side)
        p += rng.normal(scale=0.001, size=p.shape)
        yaw_start = np.deg2rad(rng.normal(0.0, 5.0))
        yaw_turn = np.deg2rad(90.0 + rng.uniform(-8.0, 8.0))
        tilt = np.deg2rad(rng.uniform(10.0, 20.0))
        axis = travel / np.linalg.norm(travel)
        # rotate the downward gripper in the world frame: yaw about z, then tilt
        yaw = quat.from_rotvec((yaw_start + s * yaw_turn)[:, None] * np.array([0, 0, 1.0]))
        tilt_q = quat.from_rotvec((tilt * bump)[:, None] * axis)
        q = quat.multiply(tilt_q, quat.multiply(yaw, down))
        q = quat.exp_map(q, rng.normal(scale=np.deg2rad(0.5), size=(n_samples, 3)))
        positions.append(p)
        quaternions.append(q)
        times.append(t)
        labels.append(np.full(n_samples, k))
    return PoseData(np.concatenate(positions), np.concatenate(quaternions),
                    time=np.concatenate(times), demo=np.concatenate(labels), name="demos")


def reachable(n: int = 50_000, seed: int = 2) -> tuple[dict, Robot]:
    robot = Robot.from_urdf(HERE / "robots" / "panda" / "panda.urdf", load_meshes=False)
    joints = robot.random_configurations(n, seed).astype(np.float32)
    # float32 rounding may step just outside a limit: clip to the float32 inside.
    lo = robot.joint_limits[:, 0].astype(np.float32)
    hi = robot.joint_limits[:, 1].astype(np.float32)
    lo = np.where(lo < robot.joint_limits[:, 0], np.nextafter(lo, np.float32(np.inf)), lo)
    hi = np.where(hi > robot.joint_limits[:, 1], np.nextafter(hi, np.float32(-np.inf)), hi)
    joints = np.clip(joints, lo, hi)
    positions, quaternions = robot.fk(joints.astype(np.float64), robot.default_link)
    return {"positions": positions, "quaternions": quaternions, "joints": joints,
            "name": np.array(f"panda reachable {robot.default_link}")}, robot


def main(which: list[str]) -> None:
    OUT.mkdir(exist_ok=True)
    if "full_turn" in which:
        save_poses(OUT / "full_turn.csv", full_turn())
        print("wrote", OUT / "full_turn.csv")
    if "demos" in which:
        save_poses(OUT / "demos.csv", demos())
        print("wrote", OUT / "demos.csv")
    if "reachable" in which:
        arrays, _ = reachable()
        np.savez_compressed(OUT / "panda_reachable.npz", **arrays)
        print("wrote", OUT / "panda_reachable.npz")


if __name__ == "__main__":
    main(sys.argv[1:] or ["full_turn", "demos", "reachable"])
