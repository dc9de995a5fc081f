"""The arguments of the newer APIs, fuzzed with Hypothesis (derandomized): conditioning,
models from parameters, rigid transforms, products, antipodal grasps and grippers, tool
frames, IK/FK with a TCP, reachability models, base placement, task-parameterised models
and demonstrations.

Each example is one case of the harness: a clean ``ValueError``/``OSError`` naming the
argument, or an accepted call with finite output and unit quaternions. Robots are a tiny
six-joint arm and sizes are tiny, so the default run takes seconds.
"""

from __future__ import annotations

import copy
import dataclasses
import warnings

import numpy as np
import pytest
import trimesh
from fuzzlib import assert_unit, case_params, classify, clustered_poses, hypothesis_settings
from hypothesis import given
from hypothesis import strategies as st

import qgmm
from qgmm import QGMM, Space
from qgmm import quaternion as Q
from qgmm.data import Demonstration, load_demonstrations, save_demonstrations
from qgmm.grasps import antipodal_grasps
from qgmm.grippers import ParallelGripper
from qgmm.kinematics import ToolFrame
from qgmm.robot import Robot
from qgmm.tp import TaskParameterizedQGMM, ViaPoint

POSE = Space(position=3, orientation="quaternion")
BUDGETS = [pytest.param(30, id="default"),
           pytest.param(300, id="long", marks=pytest.mark.fuzz_long)]

#: (parent, child, origin, axis) of the six revolute joints of a small arm.
_JOINTS = [("base", "a", "0 0 0.3", "0 0 1"), ("a", "b", "0 0 0.1", "0 1 0"),
           ("b", "c", "0.3 0 0", "0 1 0"), ("c", "d", "0.2 0 0", "1 0 0"),
           ("d", "e", "0.05 0 0", "0 1 0"), ("e", "tool", "0.05 0 0", "1 0 0")]
ARM_URDF = ('<?xml version="1.0"?>\n<robot name="arm6">\n'
            + "".join(f'<link name="{n}"/>' for n in ("base", "a", "b", "c", "d", "e", "tool"))
            + "".join(f'<joint name="j{i}" type="revolute"><parent link="{p}"/><child '
                      f'link="{c}"/><origin xyz="{o}"/><axis xyz="{a}"/><limit lower="-3" '
                      'upper="3" effort="1" velocity="1"/></joint>\n'
                      for i, (p, c, o, a) in enumerate(_JOINTS, 1))
            + "</robot>\n")


_settings = hypothesis_settings
X40 = clustered_poses()
MODEL = QGMM(POSE, 2, random_state=0).fit(X40)
DIAG = QGMM(POSE, 2, covariance_type="diag", random_state=0).fit(X40)
TIMED = QGMM(Space(time=1, position=3), 2, random_state=0).fit(
    np.column_stack([np.linspace(0.0, 1.0, 40), X40[:, :3]]))

_ARRAYS = st.sampled_from([
    np.zeros(0), np.zeros(3), np.ones(4), np.ones(7), np.zeros((2, 3)), np.ones((2, 4)),
    np.full(3, np.nan), np.full(4, np.inf), np.full(3, 1e308), np.full(4, 1e-300),
    np.array(["a", "b", "c"]), np.ones(3, dtype=complex), np.ones((2, 2, 2)),
    np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 0.0]), [[1.0, 2.0], [3.0]],
    np.array([1, 2, 3], dtype=object), np.ones(3, dtype=bool)])
WEIRD = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4),
    st.lists(st.floats(allow_nan=True), max_size=4), st.just([]), st.just({}),
    st.just({"position": [0.0, 0.0, 0.0]}), st.just({"orientation": [1.0, 0.0, 0.0, 0.0]}),
    st.just(object()), st.just(np.int64(3)), st.just(np.float32(0.5)),
    st.sampled_from(["position", "orientation", "full", "diag", "panda", "tool", "base",
                     "object", "start"]),
    st.just(np.random.default_rng(0)), st.just(2**70), st.just(-1), _ARRAYS)
NAMES = ["inputs", "output", "variable", "rotation", "translation", "weights", "means", "space",
         "covariances", "covariance_type", "space", "steps", "model", "a", "b"]


#: Counts at least this large must be refused by the API's upper bound (a hang or a
#: MemoryError otherwise); counts between an affordable limit and this are capped.
HUGE = 10**9


def _capped(value, limit):
    """``limit`` for an affordable-but-slow count above it, else ``value`` unchanged (so
    that huge counts still meet the API's bound)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) \
            and limit < value < HUGE:
        return limit
    return value


def _pose_check(out):
    if isinstance(out, QGMM):
        for name in out.space.quaternion_names:
            assert_unit(out.means_[:, out.space.columns(name)], "means_")


# ------------------------------------------------------------------ mixture APIs
@pytest.mark.parametrize("budget", BUDGETS)
def test_condition_arguments(budget):
    inputs = st.one_of(WEIRD, st.fixed_dictionaries({"position": WEIRD}),
                       st.fixed_dictionaries({"orientation": WEIRD}),
                       st.just({"position": [1e160, 0.0, 0.0]}),
                       st.just({"position": [[0.0, 0.0, 0.0], [1.0, 1.0]]}))

    @_settings(budget)
    @given(inputs=inputs, output=st.one_of(WEIRD, st.sampled_from(["orientation", "position"])))
    def run(inputs, output):
        def go():
            c = MODEL.condition(inputs, output)
            return c, c.sample(4, random_state=0)[0]
        classify(go, NAMES, check=lambda out: _pose_check(out[0]),
                 what=f"condition({inputs!r:.40}, {output!r:.30})")
    run()


@pytest.mark.parametrize("budget", BUDGETS)
def test_from_parameters_arguments(budget):
    good = {"space": POSE, "weights": MODEL.weights_, "means": MODEL.means_,
            "covariances": MODEL.covariances_}

    @_settings(budget)
    @given(name=st.sampled_from(["space", "weights", "means", "covariances", "covariance_type",
                                 "reg_covar", "random_state", "scale"]), value=WEIRD)
    def run(name, value):
        kwargs = dict(good)
        if name == "scale":  # huge or tiny covariances
            f = value if isinstance(value, float) else 1e300
            kwargs["covariances"] = MODEL.covariances_ * f
        else:
            kwargs[name] = value

        def go():
            m = QGMM.from_parameters(**kwargs)
            X, _ = m.sample(5, random_state=0)
            assert_unit(X[:, 3:], "sample", canonical=False)
            return m, X, m.score_samples(X)
        classify(go, NAMES + [name, "reg_covar", "random_state", "variance"],
                 check=lambda out: _pose_check(out[0]),
                 what=f"from_parameters({name}={value!r:.50})")
    run()


@pytest.mark.parametrize("budget", BUDGETS)
def test_transform_and_product_arguments(budget):
    @_settings(budget)
    @given(which=st.sampled_from(["rotation", "translation", "product_a", "product_b", "steps",
                                  "far", "diag", "time_space"]), value=WEIRD)
    def run(which, value):
        def go():
            if which == "product_a":
                return qgmm.product(value, MODEL)
            if which == "diag":  # a diagonal model moved, multiplied and conditioned
                moved = DIAG.transform(value if isinstance(value, np.ndarray) and
                                       value.shape == (4,) else [0.0, 1.0, 0.0, 0.0])
                return moved, qgmm.product(DIAG, moved, steps=3), moved.condition(
                    {"position": [4.0, 0.0, 0.0]})
            if which == "time_space":  # a space without a pose: a clean error naming it
                return qgmm.product(TIMED, MODEL if value is None else TIMED)
            if which == "rotation":
                return MODEL.transform(value)
            if which == "translation":
                return MODEL.transform([1.0, 0.0, 0.0, 0.0], value)
            if which == "product_b":
                return qgmm.product(MODEL, value)
            if which == "steps":
                return qgmm.product(MODEL, MODEL, steps=value)
            t = value if isinstance(value, float) else 1e3
            return qgmm.product(MODEL, MODEL.transform([1.0, 0, 0, 0], [t, 0.0, 0.0]), steps=3)
        classify(go, NAMES, check=_pose_check, what=f"{which}({value!r:.50})")
    run()


# ------------------------------------------------------------ grasps and grippers
BOX = trimesh.creation.box((0.04, 0.05, 0.06))
GRIPPER_ARGS = ["max_opening", "finger_length", "finger_width", "finger_depth", "palm_size",
                "palm_depth", "tcp_depth", "clearance", "name"]


def _gripper(**change):
    base = dict(name="g", max_opening=0.08, finger_length=0.05, finger_width=0.02,
                finger_depth=0.01, palm_size=(0.1, 0.04, 0.02), palm_depth=0.03, tcp_depth=0.1)
    base.update(change)
    return ParallelGripper(**base)


@pytest.mark.parametrize("budget", BUDGETS)
def test_antipodal_grasps_arguments(budget):
    @_settings(budget)
    @given(name=st.sampled_from(["mesh", "n", "max_width", "friction_deg", "random_state",
                                 "gripper", "callback", *GRIPPER_ARGS]), value=WEIRD)
    def run(name, value):
        def go():
            if name in GRIPPER_ARGS:
                g = _gripper(**{name: value})
                return antipodal_grasps(BOX, 4, gripper=g, random_state=0)
            kwargs = {"mesh": BOX, "n": 4, "random_state": 0, name: value}
            if name == "n":
                kwargs["n"] = _capped(value, 50)  # a legitimately long call below 10^9
            return antipodal_grasps(**kwargs)
        file = [value] if name == "mesh" and isinstance(value, str) and value else []
        # a gripper field's bound may depend on another field (clearance < max_opening / 2)
        related = GRIPPER_ARGS if name in GRIPPER_ARGS else []
        classify(go, [name, "mesh", "gripper", *file, *related],
                 what=f"antipodal_grasps({name}={value!r:.50})", timeout=30)
    run()


def _mesh_mutant(seed: int):
    """A box mesh with one seeded defect: scaled vertices, noise, dropped, flipped, repeated
    or out-of-range faces, a NaN vertex, a flat box."""
    rng = np.random.default_rng(seed)
    v, f = np.array(BOX.vertices), np.array(BOX.faces)
    kind = seed % 9
    if kind == 0:
        v = v * [1e-200, 1e-12, 1e12, 1e154, 1e200, 1e300][seed // 9 % 6]
    elif kind == 1:
        v = v + rng.normal(0.0, 0.02, v.shape)
    elif kind == 2:
        f = f[rng.random(len(f)) < 0.6]
    elif kind == 3:
        f = f[:, ::-1]
    elif kind == 4:
        f = np.tile(f, (int(rng.integers(2, 500)), 1))
    elif kind == 5:
        f = f.copy()
        f[rng.integers(len(f)), rng.integers(3)] = rng.choice([-1, len(v), 2**40])
    elif kind == 6:
        v = v.copy()
        v[rng.integers(len(v)), rng.integers(3)] = rng.choice([np.nan, np.inf, 1e308])
    elif kind == 7:
        v = v * [1.0, 1.0, rng.choice([0.0, 1e-12, 1e-6])]
    else:
        v = np.concatenate([v, rng.normal(size=(5, 3))])
        f = np.concatenate([f, rng.integers(0, len(v), (int(rng.integers(1, 20)), 3))])
    return trimesh.Trimesh(v, f, process=False)


@pytest.mark.parametrize("seed", case_params(18, 162))
def test_antipodal_grasps_of_mutated_meshes(seed):
    mesh = _mesh_mutant(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # dropped repeated faces are reported
        classify(lambda: antipodal_grasps(mesh, 4, random_state=seed), ["mesh"],
                 what=f"antipodal_grasps(mutant {seed})", timeout=30)


# ------------------------------------------------------- tool frames and the robot
@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    path = tmp_path_factory.mktemp("arm") / "arm3.urdf"
    path.write_text(ARM_URDF, encoding="utf-8")
    return Robot.from_urdf(path, load_meshes=False)


@pytest.mark.parametrize("budget", BUDGETS)
def test_tool_frame_and_tcp_arguments(budget, arm):
    q0 = arm.random_configurations(3, rng=0)
    P, R = arm.fk(q0)

    @_settings(budget)
    @given(which=st.sampled_from(["link", "translation", "quaternion", "rpy", "fk", "ik",
                                  "sample", "ik_tcp_link"]), value=WEIRD)
    def run(which, value):
        def go():
            if which == "link":
                tcp = ToolFrame(value)
                return arm.fk(q0, tcp=tcp)
            if which == "translation":
                return arm.fk(q0, tcp=ToolFrame("tool", translation=value))
            if which == "quaternion":
                return arm.fk(q0, tcp=ToolFrame("tool", quaternion=value))
            if which == "rpy":
                return arm.fk(q0, tcp=ToolFrame.from_rpy("tool", rpy=value))
            if which == "fk":
                return arm.fk(q0, tcp=value)
            if which == "ik":
                r = arm.ik(P, R, tcp=value, n_starts=2, random_state=0, max_iter=20)
                return r.q, r.success
            if which == "ik_tcp_link":
                r = arm.ik(P, R, tcp=ToolFrame("tool", (0.0, 0.0, 0.1)), link=value,
                           n_starts=2, random_state=0, max_iter=20)
                return r.q, r.success
            return arm.sample_reachable(5, rng=0, tcp=value)
        classify(go, ["tcp", "link", "translation", "quaternion", "rpy", "ToolFrame", "q"],
                 what=f"{which}({value!r:.50})")
    run()


# ------------------------------------------------------------- pinned outcomes
def test_product_with_underflowed_pairs_saves_and_loads(tmp_path):
    """Far-apart factors underflow all but one pair's weight to exactly 0: the product is
    a valid model, and what ``save`` writes ``load`` reads back exactly."""
    far = MODEL.transform([1.0, 0.0, 0.0, 0.0], [1e3, 0.0, 0.0])
    p, log_norm = qgmm.product(MODEL, far, steps=3)
    assert np.isfinite(log_norm) and np.count_nonzero(p.weights_ == 0.0) > 0
    p.save(tmp_path / "p.json")
    back = classify(lambda: qgmm.load(tmp_path / "p.json"), ["p.json"])
    assert back == "accepted"
    again = qgmm.load(tmp_path / "p.json")
    np.testing.assert_array_equal(again.weights_, p.weights_)
    np.testing.assert_array_equal(again.means_, p.means_)
    np.testing.assert_array_equal(again.score_samples(X40), p.score_samples(X40))


# ------------------------------------------------------ reachability and placement
@pytest.fixture(scope="module")
def reach(arm):
    """A reach model of the tiny arm at toy size (fitted once, in well under a second)."""
    return qgmm.ReachModel.fit(arm, n_samples=400, n_components=2, n_candidates=200,
                               fk_components=2, ik_starts=1, tolerance=(0.01, 5.0),
                               random_state=0)


def _grasp_model():
    rng = np.random.default_rng(3)
    q = Q.exp_map(np.array([1.0, 0.0, 0.0, 0.0]), 0.2 * rng.normal(size=(30, 3)))
    X = np.column_stack([0.02 * rng.normal(size=(30, 3)), q])
    return QGMM(POSE, 1, random_state=0).fit(X)


REACH_FIT = {"link": "tool", "tcp": None, "n_samples": 400, "n_components": 2,
             "n_candidates": 200, "tolerance": (0.01, 5.0), "fk_components": 2,
             "ik_starts": 1, "random_state": 0, "callback": None}
#: Accepted values above these make a fit legitimately long, not a robustness case.
REACH_COSTLY = {"n_samples": 2000, "n_components": 4, "n_candidates": 400,
                "fk_components": 4, "ik_starts": 3}


@pytest.mark.parametrize("budget", BUDGETS)
def test_reach_model_fit_and_probability_arguments(budget, arm, reach):
    @_settings(budget)
    @given(name=st.sampled_from([*REACH_FIT, "positions", "quaternions"]), value=WEIRD)
    def run(name, value):
        def go():
            if name == "positions":
                return reach.probability(value, [1.0, 0.0, 0.0, 0.0])
            if name == "quaternions":
                return reach.probability([0.3, 0.0, 0.3], value)
            value_ = _capped(value, REACH_COSTLY[name]) if name in REACH_COSTLY else value
            m = qgmm.ReachModel.fit(arm, **{**REACH_FIT, name: value_})
            return m.probability([[0.3, 0.0, 0.3]], [[1.0, 0.0, 0.0, 0.0]])
        classify(go, [name, "tolerance", "link", "tcp"],
                 what=f"ReachModel.fit({name}={value!r:.50})")
    run()


REACHABLE = {"level": 0.01, "n_samples": 50, "random_state": 0, "threshold": None,
             "reach_data": None, "refine_steps": 1, "overlap": False, "verify": 2,
             "tolerance": None, "ik_starts": 1, "link": None, "tcp": None,
             "position": [0.3, 0.0, 0.3], "quaternion": [1.0, 0.0, 0.0, 0.0],
             "grasp_model": None, "robot": "arm"}


@pytest.mark.parametrize("budget", BUDGETS)
def test_reachable_grasps_arguments(budget, arm, reach):
    grasp_model = _grasp_model()

    @_settings(budget)
    @given(name=st.sampled_from(list(REACHABLE)), value=WEIRD)
    def run(name, value):
        kwargs = {**REACHABLE, "grasp_model": grasp_model, "robot": arm, name: value}
        for key, limit in (("n_samples", 500), ("verify", 8), ("refine_steps", 5),
                           ("ik_starts", 3)):
            kwargs[key] = _capped(kwargs[key], limit)
        position, quaternion, model = (kwargs.pop(k) for k in ("position", "quaternion",
                                                               "grasp_model"))

        def go():
            return _reachable_numbers(qgmm.reachable_grasps(reach, model, position,
                                                            quaternion, **kwargs))
        classify(go, [name, "reach", "grasp"], check=_unit_best,
                 what=f"reachable_grasps({name}={value!r:.50})")
    run()


def _reachable_numbers(out) -> dict:
    """The numbers of a ``ReachableGrasps`` (``overlap`` and ``threshold`` are NaN by
    design for a calibrated reach model, which is neither a QGMM nor thresholded; the IK
    errors are NaN without a robot)."""
    nan_by_design = ("overlap", "threshold", "best_position_error_mm", "best_angle_error_deg")
    return {k: v for k, v in vars(out).items()
            if k not in nan_by_design and isinstance(v, (np.ndarray, float, int))}


def _unit_best(out: dict) -> None:
    assert_unit(out["best_quaternion"], "best_quaternion")


PLACE = {"grasps": None, "object_pose": [0.3, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0],
         "region": (-0.5, 0.5, -0.5, 0.5), "robot": "arm", "resolution": 0.5, "n_yaw": 2,
         "base_height": 0.0, "max_grasps": 4, "refine": 1, "verify": 1, "ik_grasps": 1,
         "random_state": 0, "callback": None}
PLACE_COSTLY = {"n_yaw": 4, "max_grasps": 8, "refine": 4, "verify": 2, "ik_grasps": 2}


@pytest.mark.parametrize("budget", BUDGETS)
def test_place_base_arguments(budget, arm, reach):
    grasps = _grasp_model().sample(6, random_state=0)[0]

    @_settings(budget)
    @given(name=st.sampled_from(list(PLACE)), value=WEIRD)
    def run(name, value):
        kwargs = {**PLACE, "grasps": grasps, "robot": arm, name: value}
        for key, limit in PLACE_COSTLY.items():
            kwargs[key] = _capped(kwargs[key], limit)
        if name == "resolution" and isinstance(value, (int, float)) and 0 < value < 0.1:
            kwargs["resolution"] = 0.1

        def go():
            return _placement_numbers(qgmm.place_base(reach, **kwargs))
        classify(go, [name, "region", "grasps", "object_pose"],
                 what=f"place_base({name}={value!r:.50})")
    run()


def _demos(n=3, steps=12, seed=0):
    rng = np.random.default_rng(seed)
    times = np.linspace(0.0, 1.0, steps)
    out = []
    for i in range(n):
        fp = rng.uniform(-0.2, 0.2, (2, 3))
        fq = Q.random(2, rng)
        p = fp[1] + np.column_stack([0.1 * times, 0.05 * times, 0.2 - 0.1 * times])
        p = p + rng.normal(0.0, 1e-3, p.shape)
        q = Q.exp_map(fq[1], 0.05 * rng.normal(size=(steps, 3)))
        out.append(Demonstration(times, p, q, fp, fq, frame_names=("start", "object"),
                                 name=f"d{i}"))
    return out


DEMOS = _demos()
TP_ARGS = ["n_components", "frame_names", "timing", "gripper", "fit_method", "init", "coupled",
           "reg_covar", "tol", "max_iter", "n_init", "random_state"]
TP_COSTLY = {"n_components": 6, "max_iter": 30, "n_init": 2}
DEMO_ARGS = ["times", "positions", "quaternions", "frame_positions", "frame_quaternions",
             "gripper", "frame_names", "name", "source"]


@pytest.fixture(scope="module")
def tp_model():
    return TaskParameterizedQGMM(3, max_iter=20).fit(DEMOS)


@pytest.mark.parametrize("budget", BUDGETS)
def test_task_parameterized_arguments(budget, tp_model):
    @_settings(budget)
    @given(name=st.sampled_from([*TP_ARGS, "frame_positions", "frame_quaternions", "times",
                                 "via_points", "via_time_scale", "via_time", "via_position",
                                 "via_quaternion", "via_sigma", "via_angle_sigma"]),
           value=WEIRD)
    def run(name, value):
        fp, fq = DEMOS[0].frame_positions, DEMOS[0].frame_quaternions

        def go():
            if name in TP_ARGS:
                v = _capped(value, TP_COSTLY[name]) if name in TP_COSTLY else value
                m = TaskParameterizedQGMM(**{"n_components": 3, "max_iter": 20, name: v})
                m.fit(DEMOS)
                r = m.reproduce(fp, fq)
            elif name in ("frame_positions", "frame_quaternions", "times"):
                args = {"frame_positions": fp, "frame_quaternions": fq, "times": None,
                        name: value}
                r = tp_model.reproduce(**args)
            elif name in ("via_points", "via_time_scale"):
                r = tp_model.reproduce(fp, fq, **{name: value})
            else:
                field = {"via_time": "time", "via_position": "position",
                         "via_quaternion": "quaternion", "via_sigma": "position_sigma",
                         "via_angle_sigma": "orientation_sigma_deg"}[name]
                via = {"time": 0.5, "position": [0.0, 0.0, 0.2], field: value}
                r = tp_model.reproduce(fp, fq, via_points=[ViaPoint(**via)])
            return {k: v for k, v in vars(r).items() if isinstance(v, np.ndarray)}

        def check(out):
            for k, v in out.items():
                if v.ndim == 2 and v.shape[1] == 4 and "quat" in k:
                    assert_unit(v, k, canonical=False)
        classify(go, [name, "demo", "frame", "via", "time", "position", "quaternion",
                      "sigma"], check=check, what=f"tp({name}={value!r:.50})")
    run()


@pytest.mark.parametrize("budget", BUDGETS)
def test_demonstration_arguments(budget, tmp_path_factory, monkeypatch):
    folder = tmp_path_factory.mktemp("demos")
    monkeypatch.chdir(tmp_path_factory.mktemp("cwd"))  # folders given as relative names
    d = DEMOS[0]
    good = {k: getattr(d, k) for k in DEMO_ARGS}

    @_settings(budget)
    @given(name=st.sampled_from([*DEMO_ARGS, "load", "object_offset", "moving_object",
                                 "rate_hz", "save_demos", "save_folder", "changed",
                                 "fit_demos"]),
           value=WEIRD, field=st.sampled_from(DEMO_ARGS))
    def run(name, value, field):
        def go():
            target = folder / f"s{abs(hash(repr((name, field, value)))) % 10**6}"
            if name == "save_demos":
                save_demonstrations(value, target)
                return [b.positions for b in load_demonstrations(target)]
            if name == "save_folder":
                save_demonstrations(DEMOS, value)
                return [b.positions for b in load_demonstrations(value)]
            if name == "changed":  # a field reassigned after construction, then saved
                demo = copy.copy(d)
                setattr(demo, field, value)
                save_demonstrations([demo], target)
                back, demo = load_demonstrations(target)[0], dataclasses.replace(demo)
                for key in ("times", "positions", "quaternions", "frame_positions",
                            "frame_quaternions"):
                    np.testing.assert_array_equal(getattr(back, key), np.asarray(
                        getattr(demo, key), dtype=float), err_msg=key)
                return back.positions
            if name == "fit_demos":
                demos = value if isinstance(value, list) and value else [DEMOS[0], value]
                return TaskParameterizedQGMM(2, max_iter=10).fit(demos).reproduce(
                    d.frame_positions, d.frame_quaternions).positions
            if name in DEMO_ARGS:
                demo = Demonstration(**{**good, name: value})
                target = folder / f"d{abs(hash(repr(value))) % 1000}"
                save_demonstrations([demo], target)
                back = load_demonstrations(target)
                return [(b.times, b.positions, b.quaternions) for b in back]
            if name == "load":
                return [b.positions for b in load_demonstrations(value)]
            save_demonstrations(DEMOS, folder / "good")
            return [b.positions for b in load_demonstrations(folder / "good",
                                                             **{name: value})]
        classify(go, [name, field, "path", "folder", "demo", "times", "positions",
                      "quaternions", "frame", "file"],
                 what=f"demonstration({name}={value!r:.50}, {field})")
    run()


def test_robot_argument_that_is_not_a_robot_is_clean_error(arm, reach):
    """``robot=`` of reachable_grasps, place_base and ReachModel.fit is checked first."""
    grasps = _grasp_model().sample(4, random_state=0)[0]
    for bad in (False, 5, "arm", object()):
        assert classify(lambda bad=bad: qgmm.place_base(
            reach, grasps, PLACE["object_pose"], PLACE["region"], robot=bad), ["robot"]
        ) == "error"
        assert classify(lambda bad=bad: qgmm.reachable_grasps(
            reach, _grasp_model(), [0.3, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0], robot=bad),
            ["robot"]) == "error"
        assert classify(lambda bad=bad: qgmm.ReachModel.fit(bad), ["robot"]) == "error"


@pytest.mark.parametrize("via_points", [None, 5, 0.5, object()])
def test_via_points_that_are_not_a_list_are_clean_error(tp_model, via_points):
    d = DEMOS[0]
    assert classify(lambda: tp_model.reproduce(d.frame_positions, d.frame_quaternions,
                                               via_points=via_points), ["via_points"]) == "error"


def test_via_points_count_is_bounded_before_checking(tp_model):
    d = DEMOS[0]
    many = [ViaPoint(0.5, [0.0, 0.0, 0.2])] * 1001
    assert classify(lambda: tp_model.reproduce(d.frame_positions, d.frame_quaternions,
                                               via_points=many), ["1000"]) == "error"


@pytest.mark.parametrize("label", ["name", "source"])
@pytest.mark.parametrize("value", [np.zeros(0), None, 5, ["a"]])
def test_demonstration_name_and_source_must_be_strings(label, value):
    d = DEMOS[0]
    args = {k: getattr(d, k) for k in DEMO_ARGS}
    assert classify(lambda: Demonstration(**{**args, label: value}), [label]) == "error"


def test_from_parameters_complex_or_string_parameters_are_clean_error():
    for name in ("weights", "means", "covariances"):
        value = getattr(MODEL, f"{name}_")
        for bad in (value.astype(complex), value.astype(str)):
            kwargs = {"space": POSE, "weights": MODEL.weights_, "means": MODEL.means_,
                      "covariances": MODEL.covariances_, name: bad}
            assert classify(lambda kwargs=kwargs: QGMM.from_parameters(**kwargs),
                            [name]) == "error"


@pytest.mark.parametrize("big", [1.3407807929942597e154, 1e200, 1e308])
def test_transform_by_a_quaternion_with_components_above_1e154(big):
    """The rotation's norm is taken without overflow: r and r * big give one model."""
    r = np.array([0.5, 0.5, -0.5, 0.5])
    moved = MODEL.transform(r, [0.1, 0.0, 0.0])
    assert classify(lambda: MODEL.transform(r * big, [0.1, 0.0, 0.0]), ["rotation"],
                    check=_pose_check) == "accepted"
    np.testing.assert_allclose(MODEL.transform(r * big, [0.1, 0.0, 0.0]).means_,
                               moved.means_, atol=1e-15)
    one = np.array([0.0, 0.0, 0.0, big])
    np.testing.assert_allclose(MODEL.transform(one).means_,
                               MODEL.transform([0.0, 0.0, 0.0, 1.0]).means_, atol=1e-15)


def test_condition_on_an_astronomically_far_query_is_clean_error():
    """|u|² of the conditional rotation overflows: an error naming the inputs, no inf."""
    for x in (1e160, -1e200, 1e308):
        assert classify(lambda x=x: MODEL.condition({"position": [x, 0.0, 0.0]}),
                        ["inputs"]) == "error"
    assert classify(lambda: MODEL.condition({"position": [1e3, 0.0, 0.0]}),
                    check=_pose_check) == "accepted"


def test_ik_link_that_is_an_array_with_tcp(arm):
    P, R = arm.fk(arm.random_configurations(2, rng=0))
    assert classify(lambda: arm.ik(P, R, link=np.zeros(0), tcp=ToolFrame("tool"),
                                   n_starts=1, random_state=0), ["link"]) == "error"


@pytest.mark.parametrize("field, value", [
    ("positions", np.full((12, 3), np.nan)), ("times", np.arange(11.0)),
    ("quaternions", np.zeros((12, 4))), ("frame_positions", [0.0, 0.0, 0.0]),
    ("frame_quaternions", np.ones((2, 4), dtype=complex)), ("name", {"a": 1}),
    ("frame_names", object()), ("gripper", "open"), ("positions", np.int64(3))])
def test_save_demonstrations_checks_fields_changed_after_construction(tmp_path, field,
                                                                      value):
    """Nothing is written from a Demonstration whose field was reassigned with a bad value."""
    demo = copy.copy(DEMOS[0])
    setattr(demo, field, value)
    assert classify(lambda: save_demonstrations([demo], tmp_path / "out"),
                    [field, "demo"]) == "error"
    assert not (tmp_path / "out").exists()


def test_save_demonstrations_writes_the_checked_values(tmp_path):
    """A quaternion of norm 2 assigned after construction is saved normalised, as the
    constructor would have made it, and loads back exactly."""
    demo = copy.copy(DEMOS[0])
    demo.quaternions = 2.0 * DEMOS[0].quaternions
    save_demonstrations([demo], tmp_path / "out")
    back = load_demonstrations(tmp_path / "out")[0]
    want = dataclasses.replace(demo)
    np.testing.assert_allclose(np.linalg.norm(back.quaternions, axis=1), 1.0, atol=1e-15)
    for key in ("times", "positions", "quaternions", "frame_positions", "frame_quaternions"):
        np.testing.assert_array_equal(getattr(back, key), getattr(want, key), err_msg=key)


@pytest.mark.parametrize("folder", [None, 5, ["a"], "with\0nul"])
def test_save_demonstrations_folder_that_is_not_a_path(folder, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert classify(lambda: save_demonstrations(DEMOS, folder), ["folder"]) == "error"


@pytest.mark.parametrize("name", ["timing", "init", "fit_method"])
@pytest.mark.parametrize("value", [np.zeros(0), np.array(["time"]), ["time"], 3])
def test_task_parameterized_choices_that_are_not_strings(name, value):
    assert classify(lambda: TaskParameterizedQGMM(3, **{name: value}), [name]) == "error"


def test_reproduce_times_beyond_1e150_are_clean_error(tp_model):
    d = DEMOS[0]
    for t in (1e151, -1e200, 1e308):
        assert classify(lambda t=t: tp_model.reproduce(
            d.frame_positions, d.frame_quaternions, times=[0.0, t]), ["times"]) == "error"
        assert classify(lambda t=t: tp_model.reproduce(
            d.frame_positions, d.frame_quaternions,
            via_points=[ViaPoint(t, [0.0, 0.0, 0.2])]), ["via_points[0].time"]) == "error"
    assert classify(lambda: tp_model.reproduce(d.frame_positions, d.frame_quaternions,
                                               times=[0.0, 1e150])) == "accepted"


def test_reachable_grasps_object_pose_checks(arm, reach):
    grasp_model = _grasp_model()
    for position, quaternion, name in (
            (np.ones(3, dtype=complex), [1.0, 0.0, 0.0, 0.0], "position"),
            ([0.3, 0.0, 0.3], np.ones(4, dtype=complex), "quaternion"),
            ([1e300, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], "position"),
            ([0.3, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0], "quaternion")):
        assert classify(lambda p=position, q=quaternion: qgmm.reachable_grasps(
            reach, grasp_model, p, q, n_samples=20, random_state=0), [name]) == "error"
    # a quaternion with components above 1e154 is normalised without overflow
    assert classify(lambda: _reachable_numbers(qgmm.reachable_grasps(
        reach, grasp_model, [0.3, 0.0, 0.3], [1e300, 0.0, 0.0, 0.0], n_samples=20,
        random_state=0)), check=_unit_best) == "accepted"


def test_place_base_bounds_coordinates(reach):
    grasps = _grasp_model().sample(4, random_state=0)[0]
    pose, region = PLACE["object_pose"], PLACE["region"]
    run = dict(resolution=0.5, n_yaw=2, refine=1, verify=0)
    cases = [({"base_height": 1.3407807929942597e154}, "base_height"),
             ({"region": (-1e300, 1e300, 0.0, 0.0)}, "region"),
             ({"object_pose": [1e200, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]}, "object_pose"),
             ({"object_pose": [0.3, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0]}, "object_pose"),
             ({"grasps": np.column_stack([grasps[:, :3], np.zeros((4, 4))])}, "grasps"),
             ({"region": (-1e140, 1e140, 0.0, 0.0)}, "grid")]
    for change, name in cases:
        kwargs = {"grasps": grasps, "object_pose": pose, "region": region, **run, **change}
        assert classify(lambda kwargs=kwargs: qgmm.place_base(reach, **kwargs), [name]
                        ) == "error", change
    big = grasps.copy()
    big[:, 3:] *= 1e300  # quaternions are normalised without overflow
    assert classify(lambda: _placement_numbers(qgmm.place_base(reach, big, pose, region, **run))
                    ) == "accepted"
    np.testing.assert_array_equal(qgmm.place_base(reach, big, pose, region, **run).scores,
                                  qgmm.place_base(reach, grasps, pose, region, **run).scores)


def _placement_numbers(out) -> dict:
    return {k: v for k, v in vars(out).items() if isinstance(v, (np.ndarray, float))}


@pytest.mark.parametrize("scale", [1e154, 1e200, 1e300])
def test_antipodal_grasps_mesh_coordinates_are_bounded(scale):
    """Areas and normals of a mesh this large overflow: a clean error naming the mesh."""
    mesh = trimesh.Trimesh(BOX.vertices * scale, BOX.faces, process=False)
    assert classify(lambda: antipodal_grasps(mesh, 4, random_state=0), ["mesh", "vertex"]
                    ) == "error"
    v = np.array(BOX.vertices)
    v[0, 0] = 1e308
    assert classify(lambda: antipodal_grasps(trimesh.Trimesh(v, BOX.faces, process=False), 4,
                                             random_state=0), ["mesh"]) == "error"


def test_overflowing_sums_and_norms_of_new_api_arguments(reach, tp_model):
    """Arguments whose sums or norms overflow float64 are clean errors naming them (or are
    normalised without overflow), never an overflow warning."""
    d = DEMOS[0]
    big = 1.3407807929942597e154
    assert classify(lambda: QGMM.from_parameters(POSE, np.full(2, 1e308), MODEL.means_,
                                                 MODEL.covariances_), ["weights"]) == "error"
    assert classify(lambda: reach.probability([0.0, 0.0, big], [1.0, 0.0, 0.0, 0.0]),
                    ["positions"]) == "error"
    assert classify(lambda: reach.probability([0.3, 0.0, 0.3], [0.0, 0.0, 0.0, big])
                    ) == "accepted"
    assert classify(lambda: MODEL.transform([1.0, 0.0, 0.0, 0.0], [big, 0.0, 0.0]),
                    ["translation"]) == "error"
    assert classify(lambda: qgmm.product(MODEL, MODEL.transform(
        [1.0, 0.0, 0.0, 0.0], [1e150, 0.0, 0.0]), steps=3)) == "accepted"
    via = ViaPoint(0.5, None, [0.0, 0.0, 0.0, big])
    assert classify(lambda: tp_model.reproduce(d.frame_positions, d.frame_quaternions,
                                               via_points=[via]).positions) == "accepted"


def test_zero_dimensional_non_finite_demonstration_field():
    args = {k: getattr(DEMOS[0], k) for k in DEMO_ARGS}
    for field in ("frame_positions", "times", "positions"):
        assert classify(lambda field=field: Demonstration(**{**args, field: np.inf}),
                        [field]) == "error"


def test_empty_mesh_path_and_oversized_grid_name_their_argument(reach):
    assert classify(lambda: antipodal_grasps("", 4), ["mesh"]) == "error"
    grasps = _grasp_model().sample(4, random_state=0)[0]
    assert classify(lambda: qgmm.place_base(reach, grasps, PLACE["object_pose"],
                                            (0.0, 0.0, 0.0, 2.5e6), resolution=0.5),
                    ["region"]) == "error"


@pytest.mark.parametrize("field, value", [("position", [1e308, 0.0, 0.0]),
                                          ("position_sigma", 1e300),
                                          ("orientation_sigma_deg", 1e300)])
def test_via_point_values_beyond_1e150_are_clean_error(tp_model, field, value):
    d = DEMOS[0]
    via = ViaPoint(**{"time": 0.5, "position": [0.0, 0.0, 0.2],
                      "quaternion": [1.0, 0.0, 0.0, 0.0], field: value})
    assert classify(lambda: tp_model.reproduce(d.frame_positions, d.frame_quaternions,
                                               via_points=[via]), [field]) == "error"
    via = ViaPoint(**{"time": 0.5, "position": [0.0, 0.0, 0.2],
                      "quaternion": [1.0, 0.0, 0.0, 0.0], field: 1e150 if field != "position"
                      else [1e150, 0.0, 0.0]})
    assert classify(lambda: tp_model.reproduce(d.frame_positions, d.frame_quaternions,
                                               via_points=[via]).positions) == "accepted"


@pytest.mark.parametrize("field", ["positions", "frame_positions", "quaternions", "times"])
def test_demonstration_values_beyond_1e150_are_clean_error(field):
    """A task-parameterised fit of such values overflows its second moments."""
    args = {k: getattr(DEMOS[1], k) for k in DEMO_ARGS}
    bad = {**args, field: np.asarray(args[field]) * 1e200}
    assert classify(lambda: Demonstration(**bad), [field]) == "error"
    near = dataclasses.replace(DEMOS[1], positions=DEMOS[1].positions * 1e148)
    assert classify(lambda: TaskParameterizedQGMM(3, max_iter=20).fit(
        [DEMOS[0], near, DEMOS[2]]).reproduce(DEMOS[0].frame_positions,
                                              DEMOS[0].frame_quaternions).positions
                    ) == "accepted"
