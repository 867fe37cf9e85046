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
The public library API: load a grasp, analyze it, compute K_o forward, plan springs.

Example::

    import compliance_planner as cp
    grasp = cp.load_grasp('config/examples/straight_peg_o1.yaml')
    result = cp.plan(grasp)
    result.feasible, result.springs, result.achieved_stiffness
"""

from dataclasses import dataclass

from compliance_planner.grasp import Grasp
from compliance_planner.grasp_file import grasp_from_dict, load_grasp
from compliance_planner.planning import (
    Analysis, analyze_grasp, CenterCandidate, Culprit, element_ranges, plan_grasp, PlanResult,
    scan_centers,
)
from compliance_planner.spatial import element_names, float_array, FloatArray
from compliance_planner.stiffness_mapping import forward_stiffness, preload_stiffness

__all__ = ['analyze', 'Analysis', 'CenterCandidate', 'Culprit', 'element_ranges', 'forward',
           'ForwardResult', 'Grasp', 'grasp_from_dict', 'load_grasp', 'plan', 'PlanResult',
           'scan_centers']


@dataclass(frozen=True)
class ForwardResult:
    """
    K_o computed forward from given springs (eq. 4 and 5).

    :ivar elements: element names of the space.
    :ivar stiffness: K'_o = G^T K_f G + K_geo, shape (n, n), compliance frame.
    :ivar spring_stiffness: G^T K_f G (eq. 5).
    :ivar preload_stiffness: K_geo, the force-dependent term of eq. 4 (zero without forces).
    """

    elements: tuple[str, ...]
    stiffness: FloatArray
    spring_stiffness: FloatArray
    preload_stiffness: FloatArray

    def to_dict(self) -> dict:
        """Return the JSON fields of ``compliance-planner forward``."""
        return {'elements': list(self.elements), 'stiffness': self.stiffness.tolist(),
                'spring_stiffness': self.spring_stiffness.tolist(),
                'preload_stiffness': self.preload_stiffness.tolist()}


def analyze(grasp: Grasp) -> Analysis:
    """
    Return B, the classification of every element and the rank (eq. 10/11).

    :param grasp: a grasp (from :func:`load_grasp` or built in code).
    """
    return analyze_grasp(grasp)


def forward(grasp: Grasp, K_f=None) -> ForwardResult:
    """
    Return K_o from the contacts' fixed springs (or ``K_f``) and preload forces.

    :param grasp: the grasp.
    :param K_f: optional springs in any form accepted by
        :func:`~compliance_planner.stiffness_mapping.spring_matrix`.
    """
    K_geo = preload_stiffness(grasp)
    K_spring = forward_stiffness(grasp, K_f, include_preload=False)
    return ForwardResult(element_names(grasp.space), K_spring + K_geo, K_spring, K_geo)


def plan(grasp: Grasp, desired=None, weights=None, *, ranges: bool = False, lower=None,
         upper=None) -> PlanResult:
    """
    Plan the springs for a desired K_o (default the grasp file's), nearest plan when infeasible.

    :param grasp: the grasp.
    :param desired: desired K_o, shape (n, n), compliance frame.
    :param weights: element weights, shape (n, n), 0 = don't care.
    :param ranges: also compute each element's achievable range.
    :param lower: extra per-spring lower bounds.
    :param upper: extra per-spring upper bounds (e.g. from joint limits).
    """
    return plan_grasp(grasp, _floats('desired', desired), _floats('weights', weights),
                      lower=_floats('lower', lower), upper=_floats('upper', upper),
                      with_ranges=ranges)


def _floats(name: str, value):
    """Return value as a float array (None stays None), or raise InputError naming it."""
    return None if value is None else float_array(name, value)
