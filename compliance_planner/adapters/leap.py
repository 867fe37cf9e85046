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
Adapter ``leap``: the closest scalar kP/kD of the LEAP hand node, as a recommendation.

The LEAP hand's ROS 2 node (LEAP_Hand_API ``leaphand_node.py``) declares ``kP``, ``kI``,
``kD`` and ``curr_lim`` and writes them once, at start-up, into every Dynamixel's position P
and D gain registers, with 0.75 of them on the three MCP side joints (motors 0, 4, 8). So:

- **Can be expressed**: one stiffness level and one damping level for the whole hand (and the
  fixed 0.75 ratio of the side joints).
- **Cannot**: different gains per joint or per finger, any coupling between joints (the
  off-diagonal K_theta), a change while the node runs (it has no parameter callback: a
  SetParameters call is accepted and does nothing), SI units (the registers are Dynamixel
  units; the conversion needs the servo's torque constant and gear ratio).

One job: fit ``g_i = c_i s`` to the planned diagonal gains in the least-squares sense,
``s = sum c_i k_i / sum c_i^2`` (c_i the per-motor factor), report the fit error
``||c s - k|| / ||k||``, and publish ``[kP, kD, error_P, error_D]`` (kP, kD in driver units,
errors as fractions) on ``output.leap.topic`` (default ``leap/recommended_gains``,
transient local) whenever it changes. Use it to set ``kP``/``kD`` in the launch file.

Parameters (``output.leap.*``): ``joints`` (planner joint names in motor-id order, 16;
default: the hand's joints in order), ``joint_factors`` (c per motor, default 0.75 on 0, 4, 8
and 1 elsewhere), ``stiffness_scale``, ``damping_scale`` (driver units per SI unit).
"""

import math
from typing import Mapping, Sequence

from compliance_planner.adapters import AdapterStatus, FingerCommand, positive_parameter
from compliance_planner.errors import InputError, ShapeError
import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

#: The unit conversion of this adapter: kP = scale * N*m/rad, kD = scale * N*m*s/rad.
UNITS = {
    'stiffness': 'output.leap.stiffness_scale * N*m/rad -> Dynamixel P gain register '
                 '(default 1.0, uncalibrated)',
    'damping': 'output.leap.damping_scale * N*m*s/rad -> Dynamixel D gain register '
               '(default 1.0, uncalibrated)',
}

#: LEAP motor ids 0, 4, 8 (MCP side joints of index, middle, ring) get 0.75 of kP and kD.
DEFAULT_JOINT_FACTORS = tuple(0.75 if i in (0, 4, 8) else 1.0 for i in range(16))


def closest_scalar(gains: np.ndarray, factors: np.ndarray) -> tuple[float, float]:
    """
    Return the least-squares s for ``factors * s ~ gains`` and the relative error.

    :param gains: per-joint gains, shape (m,).
    :param factors: per-joint factors c, shape (m,), not all 0.
    :return: (s, ``||c s - k|| / ||k||``; 0 when k is zero).
    """
    k = np.asarray(gains, dtype=float)
    c = np.asarray(factors, dtype=float)
    s = float(c @ k / (c @ c))
    norm = float(np.linalg.norm(k))
    return s, float(np.linalg.norm(c * s - k)) / norm if norm > 0.0 else 0.0


def _command_problem(command: FingerCommand) -> str | None:
    """Return why a finger's diagonal gains cannot be fitted (None: they can)."""
    n = len(command.joints)
    for name, values in (('joint_stiffness_diagonal', command.joint_stiffness_diagonal),
                         ('joint_damping_diagonal', command.joint_damping_diagonal)):
        try:
            v = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            return f'{name} is not numbers'
        if v.shape != (n,):
            return f'{name} has shape {v.shape}, expected ({n},)'
        if not np.all(np.isfinite(v)):
            return f'{name} is not finite'
        if np.any(v < 0.0):
            return f'{name} has a negative gain ({float(v.min()):g})'
    return None


class LeapAdapter:
    """Publish the LEAP node's closest kP/kD to the planned diagonal gains."""

    name = 'leap'

    def __init__(self, node, values: Mapping[str, object],
                 fingers: Mapping[str, Sequence[str]]) -> None:
        """
        Create the publisher.

        :param node: the planner's rclpy Node.
        :param values: flat parameters (``output.leap.*``).
        :param fingers: finger -> its planner joint names.
        :raises InputError: for a joint that is not a finger joint, or bad factors.
        """
        pre = 'output.leap.'
        self._node = node
        hand_joints = [j for js in fingers.values() for j in js]
        self._joints = tuple(values.get(pre + 'joints') or hand_joints)
        unknown = [j for j in self._joints if j not in hand_joints]
        if unknown:
            raise InputError(pre + 'joints', f'not finger joints of the hand: {unknown}')
        factors = values.get(pre + 'joint_factors')
        if not factors:
            factors = (DEFAULT_JOINT_FACTORS if len(self._joints) == 16
                       else (1.0,) * len(self._joints))
        self._factors = np.asarray(factors, dtype=float)
        if self._factors.shape != (len(self._joints),):
            raise ShapeError(pre + 'joint_factors', f'{len(self._joints)} values',
                             f'{self._factors.size} values')
        if np.any(self._factors < 0.0) or not np.any(self._factors > 0.0):
            raise InputError(pre + 'joint_factors', 'must be >= 0 and not all 0')
        self._k_scale = positive_parameter(values, pre + 'stiffness_scale', 1.0)
        self._d_scale = positive_parameter(values, pre + 'damping_scale', 1.0)
        self._k = dict.fromkeys(self._joints, np.nan)
        self._d = dict.fromkeys(self._joints, np.nan)
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        topic = str(values.get(pre + 'topic') or 'leap/recommended_gains')
        self._pub = node.create_publisher(Float64MultiArray, topic, qos)
        self._msg = Float64MultiArray()
        self._msg.layout.dim = [MultiArrayDimension(
            label='kP,kD,fit_error_P,fit_error_D', size=4, stride=4)]
        self._last: tuple[float, ...] | None = None
        self._refused: dict[str, str] = {}  # finger (or 'fit') -> why its command was refused

    def push(self, commands: Sequence[FingerCommand], now: float) -> None:
        """
        Refit kP/kD to the planned diagonal gains and publish them if they changed.

        :param commands: per-finger commands (SI).
        :param now: node clock, s (unused: nothing is sent to the hand).
        """
        for c in commands:
            problem = _command_problem(c)
            if problem:  # the finger keeps the gains it had: never a fit to them
                self._refused[c.finger] = problem
                continue
            self._refused.pop(c.finger, None)
            for j, k, d in zip(c.joints, c.joint_stiffness_diagonal, c.joint_damping_diagonal):
                if j in self._k:
                    self._k[j] = float(k)
                    self._d[j] = float(d)
        k = np.array([self._k[j] for j in self._joints])
        d = np.array([self._d[j] for j in self._joints])
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d))):
            return  # not every joint planned yet
        with np.errstate(over='ignore', invalid='ignore'):
            s_k, e_k = closest_scalar(k, self._factors)
            s_d, e_d = closest_scalar(d, self._factors)
            out = (self._k_scale * s_k, self._d_scale * s_d, e_k, e_d)
        if not all(math.isfinite(x) for x in out):
            self._refused['fit'] = f'the fit overflows (kP = {out[0]:g}, kD = {out[1]:g})'
            return
        self._refused.pop('fit', None)
        if out != self._last:
            self._msg.data = [float(x) for x in out]
            self._pub.publish(self._msg)
            self._last = out

    @property
    def recommendation(self) -> tuple[float, ...] | None:
        """Return (kP, kD, fit error P, fit error D) last published, or None."""
        return self._last

    def status(self) -> AdapterStatus:
        """Return the recommendation and how well one scalar fits the plan."""
        refused = '; '.join(f'{k}: {v}' for k, v in self._refused.items())
        if self._last is None:
            if refused:
                return AdapterStatus(self.name, 1, 'commands refused, nothing published: '
                                                   + refused)
            return AdapterStatus(self.name, 0, 'waiting for gains of every joint')
        kp, kd, ek, ed = self._last
        values = (('kP', f'{kp:.6g}'), ('kD', f'{kd:.6g}'),
                  ('fit error P', f'{100 * ek:.1f} %'), ('fit error D', f'{100 * ed:.1f} %'))
        if refused:
            return AdapterStatus(self.name, 1, 'commands refused, the last recommendation kept: '
                                               + refused, values)
        return AdapterStatus(self.name, 0, 'recommended kP/kD published (set them at the LEAP '
                                           'node start-up)', values)

    def close(self) -> None:
        """Destroy the publisher."""
        self._node.destroy_publisher(self._pub)


__all__ = ['closest_scalar', 'DEFAULT_JOINT_FACTORS', 'LeapAdapter', 'UNITS']
