# Copyright 2026 compliance_planner maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Per-hand gains update through the facade against the bare Pinocchio calls, same run.

One update = forward kinematics (joint Jacobians + frame placements), four contact-point
Jacobians in the base frame, four K_theta = J^T K_f J. The baseline makes the same Pinocchio
calls and the same numpy arithmetic inline. Target: facade / bare <= 1.5. Writes
bench/results/gains.json. Run: ``.venv/bin/python bench/bench_gains.py``.
"""

import argparse
import json
from pathlib import Path
import platform
import sys
import timeit

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from compliance_planner.finger_kinematics import load_hand  # noqa: E402
from compliance_planner.joint_gains import joint_stiffness  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

TARGET = 1.5


def skew(v):
    """Return [v]x."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def main(argv=None) -> int:
    """Run the benchmark; return 0 when the ratio meets the target."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--output', type=Path,
                        default=ROOT / 'bench' / 'results' / 'gains.json',
                        help='where to write the results (default: %(default)s)')
    args = parser.parse_args(argv)
    hand = load_hand(ROOT / 'config' / 'allegro_right.yaml')
    model = hand._model
    data = model.createData()
    rng = np.random.default_rng(0)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    q = lo + (hi - lo) * (0.2 + 0.6 * rng.random(model.nq))
    hand.update(q)
    fingers = hand.finger_names
    points = {f: hand.tip_position(f) + rng.normal(size=3) * 0.003 for f in fingers}
    K_f = {f: np.diag([150.0, 200.0, 300.0]) for f in fingers}
    frame_ids = {f: model.getFrameId(hand.finger(f).tip_link) for f in fingers}
    idx_v = {f: np.array([model.joints[model.getJointId(j)].idx_v
                          for j in hand.finger(f).joints]) for f in fingers}
    base_id = model.getFrameId(hand.base_frame)

    # the Allegro palm is the model's root: base frame = world, as the bare code assumes
    assert model.frames[base_id].parentJoint == 0
    pin.framesForwardKinematics(model, data, q)
    assert np.allclose(data.oMf[base_id].homogeneous, np.eye(4))

    def bare():
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        out = []
        for f in fingers:
            fid = frame_ids[f]
            J6 = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:, idx_v[f]]
            r = points[f] - data.oMf[fid].translation
            J = J6[:3] - skew(r) @ J6[3:]
            out.append(J.T @ K_f[f] @ J)
        return out

    def facade():
        hand.update(q)
        return [joint_stiffness(hand.contact_jacobian(f, points[f]), K_f[f]) for f in fingers]

    for a, b in zip(bare(), facade()):
        assert np.allclose(a, b, atol=1e-12)
    number = 2000
    t_bare = min(timeit.repeat(bare, number=number, repeat=7)) / number
    t_facade = min(timeit.repeat(facade, number=number, repeat=7)) / number
    ratio = t_facade / t_bare
    result = {
        'benchmark': 'per-hand gains update: FK + 4 contact Jacobians + 4 K_theta (Allegro)',
        'bare_pinocchio_us': round(t_bare * 1e6, 2),
        'facade_us': round(t_facade * 1e6, 2),
        'ratio': round(ratio, 3),
        'target_ratio_max': TARGET,
        'meets_target': bool(ratio <= TARGET),
        'python': platform.python_version(),
        'pinocchio': pin.__version__,
        'numpy': np.__version__,
        'machine': platform.machine(),
    }
    out = args.output
    out.write_text(json.dumps(result, indent=2) + '\n')
    print(json.dumps(result, indent=2))
    return 0 if ratio <= TARGET else 1


if __name__ == '__main__':
    sys.exit(main())
