"""The three experiments: their pieces, and the --quick runs with the paper's qualitative result.

Margins below come from the full runs (10 seeds for the rotation, docs/results/)
and from the quick runs over 5 seeds (reachable) and 4 seeds (motion); each is
well inside the spread seen there.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from qgmm import quaternion as quat
from qgmm.experiments import __main__ as cli
from qgmm.experiments import common, motion, reachable, rotation
from qgmm.experiments import run as run_experiment

QGMM_, RAW, TR = "QGMM", "raw-quaternion GMM", "TRGMM"


# ------------------------------------------------------------- helpers
def test_roc_auc_against_pair_counting():
    rng = np.random.default_rng(0)
    pos = np.round(rng.normal(1.0, 1.0, 300), 1)  # rounding makes ties
    neg = np.round(rng.normal(0.0, 1.0, 200), 1)
    pairs = (pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()
    assert common.roc_auc(pos, neg) == pytest.approx(pairs, abs=1e-12)
    assert common.roc_auc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0
    assert common.roc_auc(np.array([0.0]), np.array([0.0])) == 0.5
    with pytest.raises(ValueError, match="at least one"):
        common.roc_auc(np.array([]), np.array([1.0]))


def test_table_markdown_and_csv(tmp_path):
    t = common.Table("T", ["name", "K", "err"], digits=2)
    t.add("a", 2, 1.23456)
    t.add("b", 4, float("nan"))
    with pytest.raises(ValueError, match="does not match"):
        t.add("c", 1)
    md = t.markdown().splitlines()
    assert md[0] == "| name | K | err |" and md[2] == "| a | 2 | 1.23 |" and "n/a" in md[3]
    t.write_csv(tmp_path / "t.csv")
    rows = list(csv.reader(open(tmp_path / "t.csv")))
    assert rows[0] == ["name", "K", "err"] and float(rows[1][2]) == 1.23456


def test_rotation_paths_cross_the_sign_flip_and_noise_level():
    t = np.linspace(0.0, 2 * np.pi, 721)
    for path in rotation.PATHS:
        q = rotation.true_rotation(path, t)
        steps = np.linalg.norm(np.diff(q, axis=0), axis=1)
        angles = np.rad2deg(quat.angle(q[:-1], q[1:]))
        assert angles.max() < 2.0  # a smooth path in SO(3) ...
        assert steps.max() > 1.5  # ... whose canonical quaternion jumps to the antipode
        np.testing.assert_allclose(quat.angle(q[0], q[-1]), 0.0, atol=1e-12)  # closed
    axis = rotation.true_rotation("z-turn", np.array([0.7]))
    np.testing.assert_allclose(axis, [[np.cos(0.35), 0, 0, np.sin(0.35)]], atol=1e-15)
    X = rotation.make_data("tilted-wobble", 4000, 2.0, np.random.default_rng(1))
    assert np.all(X[:, 1] >= 0)
    noise = np.rad2deg(quat.angle(X[:, 1:], rotation.true_rotation("tilted-wobble", X[:, 0])))
    # |N(0, σ² I₃)| has mean 2 σ sqrt(2/π).
    assert noise.mean() == pytest.approx(2.0 * 2.0 * np.sqrt(2 / np.pi), rel=0.03)


def test_distance_filter_against_brute_force():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    ref_p = rng.uniform(-0.5, 0.5, (4000, 3))
    ref_q = quat.random(4000, rng)
    tree = cKDTree(ref_p)
    X = np.column_stack([rng.uniform(-0.5, 0.5, (600, 3)), quat.random(600, rng)])
    d = np.linalg.norm(X[:, None, :3] - ref_p[None], axis=2)
    ang = np.rad2deg(quat.angle(X[:, None, 3:], ref_q[None]))
    box = reachable.filter_unreachable("box", X, tree, ref_q)
    np.testing.assert_array_equal(box, ~(d < reachable.RADIUS).any(axis=1))
    ori = reachable.filter_unreachable("orientation", X, tree, ref_q)
    near = (d < reachable.RADIUS) & (ang < reachable.ANGLE_DEG)
    np.testing.assert_array_equal(ori, ~near.any(axis=1))
    assert box.any() and not box.all() and ori.any() and not ori.all()


class _SlabRobot:
    """Stands in for Robot.ik: reaches exactly the poses with x > 0.45."""

    def ik(self, P, Q, **kwargs):
        from types import SimpleNamespace

        assert kwargs["position_tol"] == 2e-3 and kwargs["angle_tol"] == 2.0
        return SimpleNamespace(success=np.asarray(P)[:, 0] > 0.45)


def test_negatives_are_the_candidates_ik_does_not_reach():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(1)
    ref_p = rng.uniform(-0.5, 0.5, (3000, 3))
    ref_q = quat.random(3000, rng)
    tree = cKDTree(ref_p)
    held_p = ref_p[:200]
    for kind in reachable.KINDS:
        neg, filt, info = reachable.make_negatives(
            kind, 300, ref_p, held_p, _SlabRobot(), np.random.default_rng(2),
            np.random.default_rng(3), tree, ref_q)
        assert neg.shape == (300, 7) and np.all(neg[:, 0] <= 0.45)
        np.testing.assert_allclose(np.linalg.norm(neg[:, 3:], axis=1), 1.0, atol=1e-12)
        if kind == "orientation":
            assert np.isin(neg[:, :3], held_p).all()  # at reachable positions
        else:
            assert np.all(neg[:, :3] >= ref_p.min(0)) and np.all(neg[:, :3] <= ref_p.max(0))
        # One batch of candidates here; drawn again from the same seed and labelled by hand.
        m = int(np.ceil(1.1 * 300)) + 32
        assert info["candidates"] == m
        X = reachable.candidates(kind, m, ref_p, held_p, np.random.default_rng(2))
        ok, far = X[:, 0] > 0.45, reachable.filter_unreachable(kind, X, tree, ref_q)
        np.testing.assert_array_equal(neg, X[~ok][:300])
        np.testing.assert_array_equal(filt, X[far][:300])
        assert info["ik_reachable"] == ok.sum() and info["filter_unreachable"] == far.sum()
        assert info["filter_wrong"] == (far & ok).sum() > 0
        assert info["filter_missed"] == (~far & ~ok).sum()

    class Everywhere:
        def ik(self, P, Q, **kwargs):
            from types import SimpleNamespace
            return SimpleNamespace(success=np.ones(len(P), bool))

    with pytest.raises(RuntimeError, match="could not make 10 'box' unreachable poses"):
        reachable.make_negatives("box", 10, ref_p, held_p, Everywhere(),
                                 np.random.default_rng(0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="kind must be"):
        reachable.candidates("sphere", 3, ref_p, held_p, rng)


def test_ik_labels_on_the_bundled_arm():
    robot, sample, _ = reachable.load_arm()
    rng = np.random.default_rng(4)
    P, Q = sample(400, rng)
    # Poses of random joint vectors are reachable (IK's false failures: ~1e-4 with 8 starts).
    assert reachable.ik_reachable(robot, P, Q, np.random.default_rng(5)).all()
    neg, _, info = reachable.make_negatives("orientation", 60, P, P, robot, rng,
                                            np.random.default_rng(6))
    assert neg.shape == (60, 7) and info["ik_reachable"] > 0
    # Unreachable stays unreachable with twice the starts and other random starts.
    again = robot.ik(neg[:, :3], neg[:, 3:], n_starts=16, random_state=7,
                     position_tol=reachable.POSITION_TOL, angle_tol=reachable.ANGLE_TOL)
    assert not again.success.any()


def test_neighbour_searches_do_not_depend_on_chunking(monkeypatch):
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    ref_p, ref_q = rng.uniform(-0.3, 0.3, (3000, 3)), quat.random(3000, rng)
    P, Q = rng.uniform(-0.3, 0.3, (2000, 3)), quat.random(2000, rng)
    tree = cKDTree(ref_p)
    whole = (reachable._near_mask(tree, ref_q, P, Q, 30.0),
             reachable._nearest_reachable_deg(tree, ref_q, P, Q))
    assert whole[0].any() and not whole[0].all()
    monkeypatch.setattr(reachable, "QUERY_CHUNK", 300)
    np.testing.assert_array_equal(reachable._near_mask(tree, ref_q, P, Q, 30.0), whole[0])
    np.testing.assert_array_equal(reachable._nearest_reachable_deg(tree, ref_q, P, Q), whole[1])


def test_lasa_lift():
    demos = motion.lasa_demos("Sshape")
    assert len(demos) == 7
    d = demos[0]
    assert d["phase"][0] == 0.0 and d["phase"][-1] == 1.0
    assert len(d["phase"]) == motion.POINTS_PER_DEMO
    angle = np.rad2deg(np.linalg.norm(quat.to_rotvec(d["orientation"]), axis=1))
    np.testing.assert_allclose(angle, motion.LIFT_DEG * np.linalg.norm(d["position"], axis=1),
                               atol=1e-9)
    assert angle[-1] < 1.0 and max(np.abs(p["position"]).max() for p in demos) <= 1.0
    assert "Multi_Models_1" not in motion.lasa_names() and len(motion.lasa_names()) == 26


# ------------------------------------------------------- the quick runs
@pytest.fixture(scope="module")
def rotation_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rotation")
    assert cli.main(["rotation", "--quick", "--quiet", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "rotation_per_seed.csv")))
    return out, rows


def _worst(rows, path, family, K):
    return np.array([float(r["worst"]) for r in rows
                     if r["path"] == path and r["family"] == family and int(r["K"]) == K])


def test_rotation_writes_its_report(rotation_run):
    out, rows = rotation_run
    for name in ("rotation.md", "rotation_summary.csv", "rotation_components.csv",
                 "rotation_error_vs_K.png", "rotation_error_along_path.png"):
        assert (out / name).stat().st_size > 0, name
    md = (out / "rotation.md").read_text()
    assert "| z-turn | 2 |" in md and "rotation_error_vs_K.png" in md
    assert (out / "rotation_error_vs_K.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cfg = rotation.settings(quick=True)
    assert len(rows) == len(rotation.PATHS) * len(cfg["components"]) * 3 * len(cfg["seeds"])


def test_rotation_qgmm_worst_case_beats_the_baselines(rotation_run):
    _, rows = rotation_run
    Ks = rotation.settings(quick=True)["components"]
    for K in Ks:
        q, raw, tr = (_worst(rows, "z-turn", f, K) for f in (QGMM_, RAW, TR))
        # Full turn about z: QGMM's worst case is a few degrees at every K; the
        # raw-quaternion GMM breaks at the w >= 0 flip (full run: >= 69° at every K).
        assert q.max() < 3.5 and raw.min() > max(20.0, 5.0 * q.max()), (K, q, raw)
        assert np.median(q) < np.median(tr), (K, q, tr)
        if K <= 4:  # few components: TRGMM's worst is >= 5x QGMM's in the full run
            assert 3.0 * q.max() < tr.min(), (K, q, tr)
        raw_tilted = _worst(rows, "tilted-wobble", RAW, K)
        assert raw_tilted.min() > 90.0, (K, raw_tilted)


def test_rotation_qgmm_needs_fewer_components(rotation_run):
    _, rows = rotation_run
    Ks = rotation.settings(quick=True)["components"]

    def fewest(family, limit):
        ok = [K for K in Ks if np.median(_worst(rows, "z-turn", family, K)) < limit]
        return min(ok) if ok else np.inf

    assert fewest(QGMM_, 2.0) <= 4 and fewest(TR, 2.0) >= 6 and fewest(RAW, 2.0) == np.inf
    assert fewest(QGMM_, 5.0) == 2 and fewest(TR, 5.0) >= 4


@pytest.fixture(scope="module")
def reachable_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reachable")
    result = run_experiment("reachable", quick=True, out=out, quiet=True)
    return out, result


def test_reachable_report_and_auc(reachable_run):
    out, result = reachable_run
    rows = {r["family"]: r for r in result.summary["rows"]}
    assert (out / "reachable.md").stat().st_size > 0 and (out / "reachable.png").stat().st_size > 0
    assert (out / "reachable_summary.csv").exists() and (out / "reachable_labels.csv").exists()
    q, raw, tr = rows[QGMM_], rows[RAW], rows[TR]
    # Quick runs over 5 seeds, IK-unreachable negatives: QGMM's AUCs are the highest, by
    # >= 0.027 (box, vs raw) and >= 0.041 / 0.097 (orientation, vs raw / TRGMM).
    assert q["auc_box"] > 0.96 and q["auc_box"] > raw["auc_box"] + 0.012
    assert raw["auc_box"] > tr["auc_box"] + 0.01
    assert q["auc_orientation"] > raw["auc_orientation"] + 0.02
    assert q["auc_orientation"] > tr["auc_orientation"] + 0.06
    assert min(r["auc_orientation"] for r in rows.values()) > 0.7  # all better than chance
    # Poses of regressed orientations at held-out positions that IK reaches (5 seeds: QGMM
    # 84-94 %, raw 82-88 %, TRGMM 75-82 %); a random orientation is reached 66 % of the time.
    assert q["pred_reachable"] > 0.8 and min(r["pred_reachable"] for r in rows.values()) > 0.7
    # Earlier protocol's metric: the regressed orientation lands nearer to a reference
    # orientation (5 seeds: QGMM 28-30° median, raw 37-38°, TRGMM 39-41°).
    assert q["near"] + 4.0 < min(raw["near"], tr["near"])
    # IK missed 2 of 5 x 1000 held-out reachable poses in 5 seeds (8 starts); the distance
    # filter called 59 % of the orientation candidates that IK reaches unreachable.
    assert result.summary["ik_false_failures"] < 0.005
    lab = result.summary["labels"][0]["orientation"]
    assert lab["filter_wrong"] > 0.3 * lab["filter_unreachable"]


@pytest.fixture(scope="module")
def motion_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("motion")
    run_experiment("motion", quick=True, out=out, quiet=True)
    rows = list(csv.DictReader(open(out / "motion_per_set.csv")))
    return out, rows


def test_motion_leave_one_out(motion_run):
    out, rows = motion_run
    assert (out / "motion.md").stat().st_size > 0 and (out / "motion.png").stat().st_size > 0
    by = {(r["data"], r["from"]): {k: float(v) for k, v in r.items() if " " in k} for r in rows}
    for task in ("time", "position"):
        b = by["bundled", task]
        # The bundled demonstrations hold the hand near 180° from the identity, where
        # w >= 0 flips: the raw-quaternion GMM's worst case is >= 4x QGMM's (4 seeds).
        assert b["raw worst"] > 2.5 * b["QGMM worst"]
        assert b["QGMM mean"] < b["raw mean"]
        # TRGMM is on par with QGMM on these compact orientation sets (within 6 %).
        assert b["QGMM mean"] < 1.15 * b["TRGMM mean"]
    for shape in motion.settings(quick=True)["lasa_shapes"]:
        p = by[f"LASA/{shape}", "position"]
        assert p["QGMM mean"] < min(p["raw mean"], 0.9 * p["TRGMM mean"]), shape


def test_cli_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["nonsense"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["reachable", "--samples", "10"])
    assert exc.value.code == 2
    with pytest.raises(ValueError, match="unknown experiment"):
        run_experiment("nonsense")
    with pytest.raises(ValueError, match="unknown rotation path"):
        rotation.true_rotation("spiral", np.zeros(2))


def test_missing_matplotlib_is_a_one_line_error_before_the_run(monkeypatch, capsys, tmp_path):
    import sys

    from qgmm.experiments.__main__ import main

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    assert main(["rotation", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "pip install 'qgmm[experiments]'" in err and not list(tmp_path.iterdir())
