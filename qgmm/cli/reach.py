"""``qgmm reach``: which grasps of an object at a pose a robot can reach."""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from .common import (
    UsageError,
    check_link,
    err,
    positive_float,
    positive_int,
    resolve_data,
    seed,
    tool_frame,
)


def add_parser(sub) -> None:
    """Add ``reach`` to the subcommands ``sub``."""
    r = sub.add_parser("reach", help="which grasps of an object at a pose can the robot reach",
                       description="For an object at a world pose: the calibrated probability "
                                   "that a grasp of each grasp-model component is reachable, "
                                   "the overall reachable fraction, and the best grasp, "
                                   "verified by the robot's IK (with its joint vector), or "
                                   "'no grasp is reachable'.")
    r.add_argument("reach_model", metavar="REACH_MODEL",
                   help="reach model file (ReachModel; with --fit it is written), or a plain "
                        "model file of the reachable space (density-threshold rule)")
    r.add_argument("grasp_model", metavar="GRASP_MODEL", help="model file of the grasps "
                   "(object frame)")
    r.add_argument("--object-pose", type=float, nargs=7, required=True,
                   metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"),
                   help="object position (m) and orientation quaternion, scalar first")
    r.add_argument("--robot", default="panda", metavar="panda|URDF",
                   help="the robot of the reach model (default: the bundled Panda); IK "
                        "verifies the best grasp")
    r.add_argument("--link", default=None, help="IK link (default: the reach model's link, "
                   "else the robot's default link)")
    r.add_argument("--tcp", type=float, nargs=6, default=None,
                   metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                   help="a tool frame fixed to the link (offset in m, roll/pitch/yaw in "
                        "radians) for --fit or a plain model (a reach model file has its own)")
    r.add_argument("--fit", action="store_true",
                   help="fit a reach model of --robot/--link (IK-labelled candidates) and "
                        "write it to REACH_MODEL first")
    r.add_argument("--candidates", type=positive_int, default=20_000,
                   help="with --fit: candidate poses labelled by IK (default 20000)")
    r.add_argument("--tolerance", type=positive_float, nargs=2, default=None,
                   metavar=("METRES", "DEGREES"),
                   help="reachable within these IK errors (default: the reach model's own; "
                        "2 mm 2 deg with --fit or a plain model)")
    r.add_argument("--verify", type=positive_int, default=128,
                   help="best-ranked draws solved by IK at most, in rank order until one is "
                        "reached (default 128)")
    r.add_argument("--level", type=positive_float, default=0.01,
                   help="plain models: reach log-density above this quantile (default 0.01)")
    r.add_argument("--reach-data", default=None, metavar="FILE",
                   help="plain models: the training poses, for the threshold (default: "
                        "samples from the model)")
    r.add_argument("--samples", type=positive_int, default=2000,
                   help="Monte Carlo draws (default 2000)")
    r.add_argument("--seed", type=seed, default=0)
    r.add_argument("--quiet", "-q", action="store_true")


def _cmd_reach(args) -> int:
    from .. import quaternion as quat
    from ..io import load
    from ..reach import reachable_grasps
    from ..reach_model import ReachModel, load_reach_model

    if not 0.0 < args.level < 1.0:
        raise UsageError(f"--level must be a quantile in (0, 1), got {args.level}")
    robot = _reach_robot(args.robot)
    tcp = _reach_tcp(args, robot)
    if args.fit:
        reach = _fit_reach_model(args, robot, tcp)
    else:
        reach = load_reach_model(args.reach_model)
    grasp = load(args.grasp_model)
    calibrated = isinstance(reach, ReachModel)
    link = args.link
    if calibrated:
        try:
            reach.check_robot(robot, link)
        except ValueError as exc:
            raise UsageError(f"{args.reach_model}: {exc} (give its robot with --robot)"
                             ) from None
        link, tcp = reach.meta["link"], reach.tool_frame
    link = link or robot.default_link
    check_link(robot, link)
    pose = np.asarray(args.object_pose, dtype=np.float64)
    reach_data = None
    if args.reach_data is not None and not calibrated:
        from ..data import load_poses

        reach_data = load_poses(resolve_data(args.reach_data)).to_array(reach.space)
    tolerance = None if args.tolerance is None else tuple(args.tolerance)
    if not calibrated and tolerance is None:
        tolerance = (2e-3, 2.0)
    res = reachable_grasps(reach, grasp, pose[:3], pose[3:], level=args.level,
                           n_samples=args.samples, random_state=args.seed,
                           reach_data=reach_data, robot=robot,
                           **({"link": link} if tcp is None else {"tcp": tcp}),
                           verify=args.verify, tolerance=tolerance)
    moved = res.grasp_model
    pos_cols = moved.space.columns("position")
    rot_cols = moved.space.columns(moved.space.quaternion_names[0])
    q_obj = quat.canonical(pose[3:] / np.linalg.norm(pose[3:]))
    if calibrated:
        m, qual = reach.meta, reach.quality
        rule = (f"reachable: calibrated P(reachable) of the reach model ({m['robot']}:"
                f"{m['link']}, IK within {m['tolerance'][0] * 1000:g} mm / "
                f"{m['tolerance'][1]:g} deg; held-out accuracy {qual['accuracy']:.3f}, "
                f"ECE {qual['ece']:.3f})")
    else:
        rule = (f"reachable: reach log-density > {res.threshold:.3f} (the {args.level:g} "
                f"quantile of the reach model's "
                f"{'training data' if reach_data is not None else 'samples'}; a plain model "
                f"file, not calibrated)")
    print(f"object at x y z = {pose[0]:.4f} {pose[1]:.4f} {pose[2]:.4f} m, "
          f"q = {' '.join(f'{v:.4f}' for v in q_obj)}; {rule}")
    print(f"{'component':>9}  {'weight':>6}  {'P(reachable)':>12}  {'+-':>5}  "
          f"{'mean x':>8} {'mean y':>8} {'mean z':>8}  mean approach (z axis)")
    for k in range(moved.n_components):
        mk = moved.means_[k]
        z = quat.to_matrix(mk[rot_cols])[:, 2]
        print(f"{k:>9}  {moved.weights_[k]:6.3f}  {res.per_component[k]:12.3f}  "
              f"{res.standard_error[k]:5.3f}  " + " ".join(f"{v:8.4f}" for v in mk[pos_cols])
              + "  " + " ".join(f"{v:+.3f}" for v in z))
    print(f"overall reachable fraction: {res.fraction:.3f} +- {res.fraction_error:.3f} "
          f"({res.n_samples} draws per component)")
    pose_text = ("x y z = " + " ".join(f"{v:.4f}" for v in res.best_position) + "  q = "
                 + " ".join(f"{v:.4f}" for v in res.best_quaternion))
    if res.best_verified:
        assert res.best_joints is not None
        p, q = robot.fk(res.best_joints, **({"link": link} if tcp is None else {"tcp": tcp}))
        err_mm = float(np.linalg.norm(p - res.best_position)) * 1000
        err_deg = float(np.degrees(quat.angle(q, res.best_quaternion)))
        print(f"best grasp (reachable, verified by IK, component {res.best_component}): "
              f"{pose_text}")
        frame = link if tcp is None else f"tool frame {tcp}"
        print(f"IK ({robot.name}:{frame}): success, position error {err_mm:.2f} mm, angle "
              f"error {err_deg:.2f} deg; joints ({', '.join(robot.joint_names)}) = "
              + " ".join(f"{v:.4f}" for v in res.best_joints))
    else:
        print(f"no grasp is reachable: IK reached none of the {res.n_verified} best-ranked "
              f"draws; the top-ranked one (NOT reachable): {pose_text}")
    return 0


def _reach_robot(spec: str):
    from ..assets import default_robot
    from ..robot import Robot

    path = default_robot() if spec == "panda" else Path(spec)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Robot.from_urdf(path, load_meshes=False)


def _reach_tcp(args, robot):
    """The --tcp tool frame on --link (or the robot's default link), or ``None``."""
    if args.tcp is None:
        return None
    link = args.link or robot.default_link
    check_link(robot, link)
    return tool_frame(link, args.tcp)


def _fit_reach_model(args, robot, tcp):
    from ..reach_model import ReachModel

    link = args.link or robot.default_link
    check_link(robot, link)
    t0 = time.perf_counter()

    def progress(stage: str, done: int, total: int) -> None:
        if not args.quiet:
            err(f"reach model: {stage} {done}/{total} ({time.perf_counter() - t0:.1f} s)")

    tolerance = (2e-3, 2.0) if args.tolerance is None else tuple(args.tolerance)
    model = ReachModel.fit(robot, link=link, tcp=tcp, n_candidates=args.candidates,
                           tolerance=tolerance, random_state=args.seed, callback=progress)
    model.save(args.reach_model)
    q = model.quality
    frame = link if tcp is None else f"tool frame {tcp}"
    err(f"wrote {args.reach_model}: reach model of {robot.name}:{frame}, held-out accuracy "
         f"{q['accuracy']:.3f}, FPR {q['fpr']:.3f}, AUC {q['auc']:.3f}, ECE {q['ece']:.3f} "
         f"({time.perf_counter() - t0:.1f} s)")
    return model


COMMANDS = {"reach": _cmd_reach}
