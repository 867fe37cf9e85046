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
Joint gains of a whole hand for a grasp, and the ``compliance-planner gains`` subcommand.

``compliance-planner gains GRASP_FILE --hand config/allegro_right.yaml --joint-positions Q_FILE
[--json]``: the grasp file's positions are in the hand's base frame, and each contact belongs
to the finger of the same name. The springs come from a plan when the grasp file has
``desired_stiffness`` (planned within the per-spring bounds that the hand's limits give), else
from the contacts' ``stiffness``. Pinocchio is imported only when the command runs.
"""

from dataclasses import dataclass
from pathlib import Path
import sys
from types import MappingProxyType
from typing import Mapping, Sequence, TYPE_CHECKING

from compliance_planner.cli import (
    desired_not_psd_warning, EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_OK, HAND_REPEAT_HELP,
    NODE_NAME, NODE_NAME_HELP, print_json, warn_frame_defaults, warn_grasp, warn_zero_weights,
)
from compliance_planner.errors import InputError, KinematicsModelError, named_with_closest
from compliance_planner.grasp import Grasp, spring_axes
from compliance_planner.joint_gains import (
    finger_gains, FingerGains, fingertip_stiffness_base, force_stiffness, null_space_basis,
    null_space_term, rigid_directions, spring_directions, spring_upper_bounds,
)
from compliance_planner.planning import plan_grasp, PlanResult
from compliance_planner.spatial import FloatArray
from compliance_planner.yaml_file import read_yaml, YamlFileError
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from compliance_planner.finger_kinematics import HandModel

__all__ = ['add_parser', 'compute_hand_gains', 'HandGains', 'load_joint_positions',
           'rigid_fingers', 'rigid_message', 'spring_bounds', 'spring_torque']

#: Relative slack when checking that a gain is within its limit.
LIMIT_RTOL = 1e-9


@dataclass(frozen=True)
class HandGains:
    """
    The gains of a hand for one grasp.

    :ivar fingers: finger in contact -> its :class:`~compliance_planner.joint_gains.FingerGains`.
    :ivar free_fingers: finger without contact -> its diagonal gains (free_space_joint_stiffness).
    :ivar spring_upper_bounds: planned-or-fixed spring name -> upper bound from the limits, N/m.
    :ivar within_limits: finger -> True when within both limits below.
    :ivar within_stiffness_limits: finger -> True when diag(K_theta) <= joint_stiffness_max.
    :ivar within_torque_limits: finger -> True when the springs' joint torques stay within
        joint_torque_max for every fingertip deflection of at most ``limits.max_deflection``
        along each spring (the bound rule's box; a plan keeps it by its bounds, fixed springs
        need not).
    :ivar rigid_directions: finger -> :func:`~compliance_planner.joint_gains.rigid_directions`
        (rows, base frame): where the finger cannot move at all and its contact pushes, so the
        grasp is stiffer than planned.
    :ivar plan: the plan when the grasp had a desired stiffness, else None.
    """

    fingers: Mapping[str, FingerGains]
    free_fingers: Mapping[str, Mapping[str, object]]
    spring_upper_bounds: Mapping[str, float]
    within_limits: Mapping[str, bool]
    within_stiffness_limits: Mapping[str, bool]
    within_torque_limits: Mapping[str, bool]
    rigid_directions: Mapping[str, FloatArray]
    plan: PlanResult | None = None

    @property
    def realizable(self) -> bool:
        """Return True when no finger is rigid along a direction its contact pushes."""
        return not any(r.shape[0] for r in self.rigid_directions.values())

    def to_dict(self) -> dict:
        """Return the JSON fields of ``compliance-planner gains`` (plan fields at top level)."""
        out = self.plan.to_dict() if self.plan is not None else {}
        fingers = {}
        for name, g in self.fingers.items():
            entry = g.to_dict()
            entry['within_limits'] = self.within_limits[name]
            entry['within_stiffness_limits'] = self.within_stiffness_limits[name]
            entry['within_torque_limits'] = self.within_torque_limits[name]
            entry['rigid_directions'] = self.rigid_directions[name].tolist()
            entry['spring_upper_bounds'] = {
                k.split('.', 1)[1]: v for k, v in self.spring_upper_bounds.items()
                if k.split('.', 1)[0] == name}
            fingers[name] = entry
        out['fingers'] = fingers
        out['realizable'] = self.realizable
        out['free_fingers'] = {k: dict(v) for k, v in self.free_fingers.items()}
        out['springs_source'] = 'plan' if self.plan is not None else 'contacts'
        return out


@dataclass(frozen=True)
class _ContactKinematics:
    name: str
    axes: tuple[str, ...]
    J: FloatArray
    D: FloatArray
    R: FloatArray
    force_base: FloatArray | None
    H: FloatArray | None


def _contact_kinematics(grasp: Grasp, hand: 'HandModel') -> list[_ContactKinematics]:
    if grasp.space != 'spatial':
        raise InputError('space', 'joint gains need a spatial grasp (a hand is 3D)')
    out = []
    for i, c in enumerate(grasp.contacts):
        if c.name not in hand.finger_names:
            raise InputError(f'contacts[{i}].name',
                             f'contact {c.name!r} has no finger of that name; fingers: '
                             f'{", ".join(hand.finger_names)}')
        axes = spring_axes(grasp.space, c.model)
        R = c.pose.rotation
        J = hand.contact_jacobian(c.name, c.pose.position)
        force = None
        H = None
        if c.force is not None and np.any(np.asarray(c.force) != 0.0):
            force = R @ np.asarray(c.force, dtype=float)
            H = hand.contact_jacobian_derivative(c.name, c.pose.position)
        out.append(_ContactKinematics(c.name, axes, J, spring_directions(R, axes), R, force, H))
    return out


def spring_bounds(grasp: Grasp, hand: 'HandModel', *, kinematics=None) -> dict[str, float]:
    """
    Return the upper bound of every spring of the grasp from the hand's limits (eq. 5).

    The hand must already be updated to the grasp's joint positions. A torsion spring ``tz``
    is not limited here (inf); its joint stiffness (``finger_gains``' ``torsion``) is added to
    K_theta and checked against the joint limits afterwards, as every gain is.

    :param grasp: a spatial grasp whose contacts are named after the fingers.
    :param hand: the hand model, updated.
    :return: spring name ``<contact>.<axis>`` -> bound, N/m, in column order.
    """
    cfg = hand.config
    out = {}
    for ck in kinematics if kinematics is not None else _contact_kinematics(grasp, hand):
        finger = hand.finger(ck.name)
        w = (hand.angular_jacobian(ck.name).T @ ck.R[:, 2]) if 'tz' in ck.axes else None
        V0 = null_space_basis(ck.J, ck.D, torsion_weights=w)
        reserved = np.zeros(ck.J.shape[1])
        tau_res = None
        if ck.force_base is not None:
            reserved = np.maximum(np.diag(force_stiffness(ck.H, ck.force_base)), 0.0)
            tau_res = ck.J.T @ ck.force_base
        # the null-space term as finger_gains makes it: capped to what the preload leaves
        K_null, c = null_space_term(V0, cfg.null_space_stiffness, finger.joint_stiffness_max,
                                    reserved=reserved)
        reserved = reserved + (np.diag(K_null) if c < 1.0
                               else cfg.null_space_stiffness * np.sum(V0 ** 2, axis=1))
        u = spring_upper_bounds(
            ck.J, ck.D, joint_stiffness_max=finger.joint_stiffness_max,
            joint_torque_max=hand.joint_torque_max(ck.name),
            max_deflection=cfg.max_deflection,
            fingertip_stiffness_max=cfg.fingertip_stiffness_max,
            reserved_stiffness=reserved, reserved_torque=tau_res)
        translational = iter(u)
        for axis in ck.axes:
            out[f'{ck.name}.{axis}'] = float('inf') if axis == 'tz' else float(
                next(translational))
    return out


def compute_hand_gains(grasp: Grasp, hand: 'HandModel', q: FloatArray) -> HandGains:
    """
    Compute every finger's joint gains for a grasp at joint positions q.

    :param grasp: spatial grasp; positions and orientations in the hand's base frame; each
        contact's name is its finger's name.
    :param hand: the hand model.
    :param q: configuration, shape (nq,) (see :meth:`HandModel.configuration`).
    :return: the gains, and the plan when the grasp has a desired stiffness.
    :raises InputError: for a contact without finger, a planar grasp, or missing springs.
    """
    hand.update(q)
    kin = _contact_kinematics(grasp, hand)
    bounds = spring_bounds(grasp, hand, kinematics=kin)
    plan = None
    if grasp.desired_stiffness is not None:
        planned = grasp.spring_names(passive=False)
        upper = np.array([bounds[s] for s in planned])
        plan = plan_grasp(grasp, upper=upper)
    cfg = hand.config
    fingers: dict[str, FingerGains] = {}
    stiffness_ok: dict[str, bool] = {}
    torque_ok: dict[str, bool] = {}
    rigid: dict[str, FloatArray] = {}
    for i, (c, ck) in enumerate(zip(grasp.contacts, kin)):
        if c.stiffness is not None:
            k = np.asarray(c.stiffness, dtype=float)
        elif plan is not None:
            k = np.array([plan.springs[f'{c.name}.{a}'] for a in ck.axes])
        else:
            raise InputError(f'contacts[{i}].stiffness',
                             'needed when the grasp file has no desired_stiffness')
        finger = hand.finger(c.name)
        torsion = None
        if 'tz' in ck.axes:  # a soft finger: its torsion spring about the contact normal
            k_tz = float(k[list(ck.axes).index('tz')])
            torsion = (k_tz, hand.angular_jacobian(c.name).T @ ck.R[:, 2])
        g = finger_gains(
            finger=c.name, joints=finger.joints, J=ck.J,
            K_f=fingertip_stiffness_base(k, ck.R, ck.axes), directions=ck.D,
            null_space_stiffness=cfg.null_space_stiffness, H=ck.H, force_base=ck.force_base,
            joint_stiffness_max=finger.joint_stiffness_max,
            singular_value_min=cfg.singular_value_min, torsion=torsion)
        fingers[c.name] = g
        stiffness_ok[c.name] = bool(np.all(np.diag(g.joint_stiffness)
                                           <= finger.joint_stiffness_max * (1.0 + LIMIT_RTOL)))
        torque_ok[c.name] = bool(np.all(
            spring_torque(ck, k, cfg.max_deflection)
            <= np.asarray(hand.joint_torque_max(c.name), dtype=float) * (1.0 + LIMIT_RTOL)))
        rigid[c.name] = rigid_directions(ck.J, ck.D)
    free = {}
    for name in hand.finger_names:
        if name not in fingers:
            f = hand.finger(name)
            free[name] = MappingProxyType({
                'joints': list(f.joints),
                'joint_stiffness_diagonal': [cfg.free_space_joint_stiffness] * len(f.joints)})
    return HandGains(fingers=MappingProxyType(fingers), free_fingers=MappingProxyType(free),
                     spring_upper_bounds=MappingProxyType(bounds),
                     within_limits=MappingProxyType({f: stiffness_ok[f] and torque_ok[f]
                                                     for f in fingers}),
                     within_stiffness_limits=MappingProxyType(stiffness_ok),
                     within_torque_limits=MappingProxyType(torque_ok),
                     rigid_directions=MappingProxyType(rigid), plan=plan)


def spring_torque(ck: _ContactKinematics, springs: FloatArray, max_deflection: float
                  ) -> FloatArray:
    """
    Return each joint's largest torque from a contact's springs and force, N*m.

    Over fingertip deflections of at most ``max_deflection`` along each spring direction (the
    box of the bound rule, docs/hands.md): ``sum_a k_a |j_a| delta + |J^T f|`` with
    ``j_a = J^T d_a``; springs within the rule's bounds keep it within joint_torque_max.

    :param ck: the contact's kinematics.
    :param springs: its spring stiffnesses along ``ck.axes``, N/m (a ``tz`` entry is left out).
    :param max_deflection: delta, m.
    """
    k = np.array([v for a, v in zip(ck.axes, np.asarray(springs, dtype=float)) if a != 'tz'])
    j = ck.J.T @ ck.D  # (n, m): joint torques per newton along each spring
    tau = np.abs(j) @ k * float(max_deflection)
    if ck.force_base is not None:
        tau = tau + np.abs(ck.J.T @ ck.force_base)
    return tau


def rigid_fingers(grasp: Grasp, hand: 'HandModel') -> dict[str, FloatArray]:
    """
    Return finger -> the directions it is rigid along and its contact pushes, when any.

    :func:`~compliance_planner.joint_gains.rigid_directions` of every contact (the hand
    updated to the grasp's joint positions); fingers without such directions are left out.
    """
    out = {}
    for ck in _contact_kinematics(grasp, hand):
        dirs = rigid_directions(ck.J, ck.D)
        if dirs.shape[0]:
            out[ck.name] = dirs
    return out


def rigid_message(finger: str, directions: FloatArray, n_joints: int) -> str:
    """Return the sentence that says a finger is rigid along directions its contact pushes."""
    dirs = '; '.join('[' + ', '.join(f'{v:.3f}' for v in u) + ']' for u in directions)
    why = (f'it has {n_joints} joint{"s" if n_joints != 1 else ""}' if n_joints < 3
           else 'its Jacobian is singular here')
    return (f'{finger} cannot move its contact point along {dirs} (base frame) at all ({why}), '
            'so it is rigid there whatever its gains: the grasp is stiffer than planned along '
            'it, and the plan is not realizable by this hand (a contact that transmits no '
            'force along it, e.g. frictionless, or another posture)')


def load_joint_positions(path: str | Path) -> dict[str, float]:
    """
    Read joint positions from a YAML or JSON file mapping joint name to radians.

    :param path: the file.
    :return: joint name -> position, rad.
    :raises InputError: when the file cannot be read or is not such a mapping.
    """
    path = Path(path)
    try:
        data = read_yaml(path)  # JSON is YAML
    except YamlFileError as exc:
        raise InputError(str(path), exc.reason) from None
    if not isinstance(data, dict) or not data:
        raise InputError(str(path), 'expected a mapping of joint name to radians')
    out = {}
    for name, value in data.items():
        if (not isinstance(name, str) or isinstance(value, bool)
                or not isinstance(value, (int, float))):
            raise InputError(f'{path}: {name}', f'expected joint name: radians, got {value!r}')
        try:
            out[name] = float(value)
        except OverflowError:  # an integer beyond a double
            raise InputError(f'{path}: {name}', 'a number too large for a double') from None
    return out


def _format_gains(result: HandGains, units: Mapping[str, tuple[str, ...]] | None = None
                  ) -> str:
    lines = []
    for name, g in result.fingers.items():
        unit = (units or {}).get(name) or ('rad',) * len(g.joints)
        prismatic = [j for j, u in zip(g.joints, unit) if u == 'm']
        gain_unit = 'N*m/rad' + (f' (N/m for the prismatic {", ".join(prismatic)})'
                                 if prismatic else '')
        flags = []
        if g.redundant:
            flags.append(f'redundant (null space {g.null_space_dimension}, '
                         f'{g.null_space_stiffness:g} N*m/rad)')
        if result.rigid_directions[name].shape[0]:
            flags.append('rigid along a direction its contact pushes (not realizable)')
        elif g.near_singular:
            flags.append('near singular' if len(g.joints) >= 3 and np.all(g.singular_values > 0)
                         else f'moves in {int(np.sum(g.singular_values > 0))} directions only')
        if not result.within_stiffness_limits[name]:
            flags.append('exceeds joint stiffness limits')
        if not result.within_torque_limits[name]:
            flags.append('exceeds joint torque limits')
        lines.append(f'{name}: ' + (', '.join(flags) if flags else 'ok'))
        lines.append('  joints:        ' + ' '.join(f'{j:>11}' for j in g.joints))
        lines.append('  diagonal gain: ' + ' '.join(f'{v:11.4g}' for v in
                                                    g.joint_stiffness_diagonal)
                     + '  ' + gain_unit)
        lines.append(f'  fingertip stiffness error of the diagonal gains: '
                     f'{100.0 * g.fingertip_stiffness_error:.1f} %')
        values = ' '.join(f'{s:.4g}' for s in g.singular_values)
        lines.append(f'  singular values of J: {values} m/rad'
                     + (' (m/m along a prismatic joint)' if prismatic else ''))
    for name, f in result.free_fingers.items():
        lines.append(f'{name}: no contact, diagonal gain '
                     f'{f["joint_stiffness_diagonal"][0]:g} N*m/rad')
    return '\n'.join(lines)


def contact_resolver(hand: 'HandModel'):
    """
    Return a grasp-file resolver for contacts given as ``{finger, link_offset, normal}``.

    The hand must be updated to the joint positions of the grasp. The contact point and inward
    normal are given in the finger's tip-link frame; see
    :meth:`~compliance_planner.finger_kinematics.HandModel.contact_frame_on_link`.

    :param hand: the hand model, updated.
    :return: ``resolver(finger, link_offset, normal) -> T_base_contact``.
    """
    def resolve(finger: str, link_offset: FloatArray, normal: FloatArray):
        return hand.contact_frame_on_link(hand.finger(finger).tip_link, link_offset, normal)
    return resolve


def hand_files(path: str | Path | Sequence[str | Path]) -> tuple[Path, ...]:
    """Return the hand files of ``--hand`` (one path, or several layered in order)."""
    if isinstance(path, (str, Path)):
        return (Path(path),)
    return tuple(Path(p) for p in path)


def hand_label(path: str | Path | Sequence[str | Path]) -> str:
    """Return how messages name the hand files: the one path, or ``a.yaml + b.yaml``."""
    return ' + '.join(str(p) for p in hand_files(path))


def check_hand_parameters(path: str | Path | Sequence[str | Path], *,
                          node_name: str = NODE_NAME) -> dict:
    """
    Check a hand configuration as the node checks its parameter file (or files).

    Every parameter against the node's schema (ranges, types, sizes, the rules between
    parameters: the node's own messages), and the names the node does not know, which are
    warned about on stderr (a misspelt name would leave its default in place). Several
    files are layered in order, as the node's several ``--params-file``
    (:func:`~compliance_planner.parameters.read_parameter_files`); the keys read are those of
    the node ``node_name`` (``right_hand/compliance_planner``: that node's alone).

    :param path: the ``ros__parameters`` YAML file, or files in order.
    :param node_name: the node whose keys are read.
    :return: the parameters read (name -> value, no defaults).
    :raises InputError: listing every invalid parameter, named with the file.
    """
    import compliance_planner.parameters as prm
    label = hand_label(path)
    values = prm.read_parameter_files(hand_files(path), node_name=node_name)
    _warn_the_key_read(path, node_name)
    try:
        specs = prm.parameter_specs(values.get('hand.fingers') or ())
    except InputError as exc:
        raise InputError(label, str(exc)) from None
    warning = prm.unknown_parameters_warning(values, specs)
    if warning:  # first: a misspelt required name is then reported as missing
        print(f'compliance-planner: warning: {label}: {warning}', file=sys.stderr)
    reasons = prm.validate_parameters(prm.with_defaults(values, specs), specs)
    if reasons:
        raise InputError(label, '; '.join(reasons))
    return values


def _warn_the_key_read(path, node_name: str) -> None:
    """
    Warn when a file's one namespaced key was read beside keys every node reads.

    ``/**:`` and ``/left_hand/compliance_planner:`` (a two-hand file, or the two keys in two
    layered files): read without a node named, the left node's values; the right node would
    read ``/**`` alone.
    """
    from compliance_planner.yaml_file import namespaced_key, node_keys
    if '/' in node_name.strip('/'):
        return  # a node named with its namespace: its own keys
    read = []  # (file, key) in the order of the layered files
    for file in hand_files(path):
        try:
            read += [(file, k) for k in node_keys(read_yaml(file) or {}, node_name)]
        except YamlFileError:
            continue
    spaced = [k for _, k in read if namespaced_key(k, node_name)]
    if not spaced or len(spaced) == len(read):
        return
    files = list(dict.fromkeys(f for f, _ in read))
    keys = (' and '.join(repr(k) for _, k in read) if len(files) == 1
            else ' and '.join(f'{k!r} ({f})' for f, k in read))
    print(f'compliance-planner: warning: {" + ".join(map(str, files))}: read {keys}, '
          f"the keys of the node {spaced[0]}; another node's are read with "
          f'--node-name NAMESPACE/{node_name}', file=sys.stderr)


def _hand_base_dir(path, node_name: str, values: Mapping) -> str | None:
    """Return the folder of the file whose ``hand.urdf_path`` is read (relative paths)."""
    import compliance_planner.parameters as prm
    files = hand_files(path)
    if 'hand.urdf_path' in values:
        for file in reversed(files):
            try:
                if 'hand.urdf_path' in prm.read_parameter_file(file, node_name=node_name):
                    return str(file.resolve().parent)
            except InputError:
                continue
    return str(files[0].resolve().parent)


def load_hand_grasp(grasp_path: str | Path, hand_path: str | Path | Sequence[str | Path],
                    q_path: str | Path, *, node_name: str = NODE_NAME):
    """
    Load a hand at given joint positions and a grasp file whose contacts may sit on its fingers.

    :param grasp_path: grasp file; positions in the hand's base frame.
    :param hand_path: hand configuration (ros__parameters YAML), or files layered in order
        (``--hand`` repeated: :func:`check_hand_parameters`).
    :param q_path: YAML or JSON mapping joint name to radians.
    :param node_name: the node whose keys of the hand files are read (``--node-name``).
    :return: (grasp, hand updated to q, q).
    """
    from compliance_planner.finger_kinematics import hand_config_from_parameters, load_hand
    from compliance_planner.grasp_file import load_grasp
    values = check_hand_parameters(hand_path, node_name=node_name)
    label = hand_label(hand_path)
    try:
        config = hand_config_from_parameters(
            values, source=label, base_dir=_hand_base_dir(hand_path, node_name, values))
        hand = load_hand(config)
    except KinematicsModelError as exc:  # name the file among the command's three
        if label in str(exc):
            raise
        raise KinematicsModelError(f'{label}: {exc}') from None
    hand_path = label
    for problem in hand.configuration_warnings():
        print(f'compliance-planner: warning: {hand_path}: {problem}', file=sys.stderr)
    positions = load_joint_positions(q_path)
    unknown = unknown_joints_warning(positions, hand.joint_names)
    if unknown:  # as the node ignores them in a JointState (a whole robot's dump, say)
        print(f'compliance-planner: warning: {q_path}: {unknown}', file=sys.stderr)
    try:
        q = hand.configuration(positions, ignore_unknown=True)
    except InputError as exc:
        raise InputError(f'{q_path}: {exc.field}', exc.problem) from None
    for problem in hand.joint_limit_violations(q):  # e.g. degrees: planned all the same
        print(f'compliance-planner: warning: {q_path}: {problem}', file=sys.stderr)
    hand.update(q)
    notes = []
    grasp = load_grasp(grasp_path, contact_resolver=contact_resolver(hand), notes=notes)
    warn_frame_defaults(grasp_path, notes)
    for problem in contacts_off_their_fingers(grasp, hand):
        print(f'compliance-planner: warning: {grasp_path}: {problem}', file=sys.stderr)
    return grasp, hand, q


def contacts_off_their_fingers(grasp: Grasp, hand: 'HandModel') -> list[str]:
    """
    Return a sentence for each contact farther from its finger than that finger's last link.

    The gains are those of a point fixed on the tip link where the contact is; a contact
    0.1 m away from the fingertip at the given joint positions is not on that finger (a grasp
    for another posture, or positions in another frame), and its gains mean nothing.

    :param grasp: the grasp, positions in the hand's base frame.
    :param hand: the hand model, updated to the joint positions.
    """
    out = []
    if grasp.space != 'spatial':
        return out  # refused by the gains' own check, with its reason
    for i, c in enumerate(grasp.contacts):
        if c.name not in hand.finger_names:
            continue  # named by the gains' own check
        distance, reach = hand.contact_reach(c.name, c.pose.position)
        if distance > reach:
            out.append(f'contacts[{i}] ({c.name!r}) is {distance:.3g} m from the last joint '
                       f'of finger {c.name!r} at these joint positions, farther than its last '
                       f'link reaches ({reach:.3g} m): not on the finger (a grasp for another '
                       f'posture, positions in another frame than the base {hand.base_frame}, '
                       'or a link_offset off the link?); its gains are those of a point fixed '
                       f'on the tip link {hand.finger(c.name).tip_link} there')
    return out


def unknown_joints_warning(names, known) -> str | None:
    """
    Return a warning naming the joint names that are not the model's, or None.

    Each with the closest joint name when one is close (a trailing space, a typo).

    :param names: the names given.
    :param known: the model's joint names.
    """
    known = set(known)
    unknown = [n for n in names if n not in known]
    if not unknown:
        return None
    return 'not joints of the hand, ignored: ' + ', '.join(
        named_with_closest(n, sorted(known)) for n in unknown)


def _cmd_gains(args) -> int:
    grasp, hand, q = load_hand_grasp(args.file, args.hand, args.joint_positions,
                                     node_name=args.node_name)
    warn_zero_weights(grasp, args.file)
    warn_grasp(grasp)
    warning = desired_not_psd_warning(grasp)
    if warning:
        print(f'compliance-planner: warning: {warning}', file=sys.stderr)
    result = compute_hand_gains(grasp, hand, q)
    if args.json:
        print_json(result.to_dict())
    else:
        if result.plan is not None:
            from compliance_planner.cli import format_plan
            print(format_plan(result.plan))
            print()
        print(_format_gains(result, {f: hand.joint_units(f) for f in result.fingers}))
    beyond = [f for f, ok in result.within_limits.items() if not ok]
    for f in beyond:  # fixed springs: a plan keeps within the limits by its spring bounds
        if not result.within_stiffness_limits[f]:
            print(f'compliance-planner: the joint stiffness of {f} exceeds '
                  f'limits.{f}.joint_stiffness_max (its diagonal gains are clipped to it)',
                  file=sys.stderr)
        if not result.within_torque_limits[f]:
            print(f'compliance-planner: the springs of {f} need more joint torque than '
                  f'limits.{f}.joint_torque_max over a fingertip deflection of '
                  f'limits.max_deflection ({hand.config.max_deflection:g} m) along each',
                  file=sys.stderr)
    for f, dirs in result.rigid_directions.items():
        if dirs.shape[0]:
            print(f'compliance-planner: {rigid_message(f, dirs, len(result.fingers[f].joints))}',
                  file=sys.stderr)
    if beyond or not result.realizable or (result.plan is not None
                                           and not result.plan.feasible):
        return EXIT_INFEASIBLE
    return EXIT_OK


def add_parser(subparsers) -> None:
    """
    Register ``gains`` on the ``compliance-planner`` subparsers.

    Exit status: 0 ok, 1 plan infeasible (gains of the nearest plan are printed), a finger's
    joint stiffness or torque beyond its limits (fixed springs), or springs, planned or fixed,
    along a direction the finger cannot move (rigid), 2 bad input (``EXIT_BAD_INPUT``, from
    the command's error handler).

    :param subparsers: the object returned by ``ArgumentParser.add_subparsers``.
    """
    p = subparsers.add_parser(
        'gains', help='joint stiffness K_theta = J^T K_f J per finger, and diagonal gains',
        description='Joint gains per finger from the planned (or fixed) fingertip springs. '
                    f'Exit status: {EXIT_OK} ok, {EXIT_INFEASIBLE} infeasible plan, joint '
                    'stiffness or torque beyond the limits (fixed springs), or springs, '
                    'planned or fixed, along a direction the finger cannot move (rigid), '
                    f'{EXIT_BAD_INPUT} bad input.')
    p.add_argument('file', help="grasp file (YAML), positions in the hand's base frame")
    p.add_argument('--hand', required=True, action='append', metavar='HAND_FILE',
                   help='hand configuration (ros__parameters YAML, e.g. '
                        'config/allegro_right.yaml); ' + HAND_REPEAT_HELP)
    p.add_argument('--node-name', default=NODE_NAME, help=NODE_NAME_HELP)
    p.add_argument('--joint-positions', required=True, metavar='Q_FILE',
                   help='YAML or JSON mapping joint name to radians')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.set_defaults(func=_cmd_gains)
