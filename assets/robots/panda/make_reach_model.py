"""Write ``panda_reach.json``: the pre-fitted reach model of the bundled Panda's TCP.

A :class:`qgmm.reach_model.ReachModel` of ``panda.urdf``'s ``panda_hand_tcp`` link at
2 mm / 2 deg, fitted with the sizes below (seeded, so a rerun on the same qgmm and
platform writes the same model). The file records the kinematics hash of the URDF it was
fitted to; :func:`qgmm.reach_model.bundled_reach_model` refuses it for other kinematics,
so rerun this script after editing the URDF:

    python assets/robots/panda/make_reach_model.py
"""

from __future__ import annotations

import time
from pathlib import Path

from qgmm.reach_model import ReachModel
from qgmm.robot import Robot

HERE = Path(__file__).resolve().parent
OUT = HERE / "panda_reach.json"
#: FK samples, IK-labelled candidates, components (reachable / unreachable, FK), seed.
N_SAMPLES, N_CANDIDATES, N_COMPONENTS, FK_COMPONENTS, SEED = 50_000, 40_000, 32, 16, 0
TOLERANCE = (0.002, 2.0)


def main() -> None:
    robot = Robot.from_urdf(HERE / "panda.urdf", load_meshes=False)
    t0 = time.perf_counter()
    model = ReachModel.fit(robot, n_samples=N_SAMPLES, n_candidates=N_CANDIDATES,
                           n_components=N_COMPONENTS, fk_components=FK_COMPONENTS,
                           tolerance=TOLERANCE, random_state=SEED)
    model.save(OUT)
    q = model.quality
    print(f"{OUT.name}: {model.size_bytes()} bytes, fitted in {time.perf_counter() - t0:.0f} s; "
          f"held-out accuracy {q['accuracy']:.3f}, FPR {q['fpr']:.3f}, AUC {q['auc']:.3f}, "
          f"ECE {q['ece']:.3f} ({q['n']} candidates)")


if __name__ == "__main__":
    main()
