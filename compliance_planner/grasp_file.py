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
Grasp files (YAML) to and from :class:`~compliance_planner.grasp.Grasp`, with precise errors.

Format (all matrices in the compliance frame, positions in the grasp's reference frame)::

    space: spatial                      # or planar
    compliance_center:
      position: [0.0, 0.0, 0.0]         # m (planar: [x, y])
      orientation: [0.0, 0.0, 0.0, 1.0] # x, y, z, w (planar: angle in rad)
    contacts:
      - name: thumb                     # unique
        hand: right                     # optional; contacts are taken hand by hand
        position: [0.02, 0.01, 0.03]    # contact point, m
        orientation: [0.0, 0.0, 0.0, 1.0]  # contact frame, z = inward normal
        model: point_with_friction      # or frictionless, soft_finger
        stiffness: [300.0, 300.0, 800.0]   # optional fixed springs: a passive contact
        bounds: {min: [0.0, 0.0, 0.0], max: [2000.0, 2000.0, .inf]}  # optional; .inf = none
        force: [0.0, 0.0, 5.0]          # optional preload, contact frame, N (eq. 4)
    desired_stiffness: [[...], ...]     # 6x6 (planar 3x3)
    weights: [[...], ...]               # optional, same shape; 0 = don't care

Every error names the field (``contacts[1].orientation``) and the problem. A quaternion
whose norm is within 1e-3 of 1 is renormalized (``spatial.rotation_from_quaternion``, as the
node takes its messages' quaternions).
"""

from collections.abc import Callable
import math
import numbers
from pathlib import Path

from compliance_planner.errors import CompliancePlannerError, GraspFileError, InputError
from compliance_planner.grasp import Contact, CONTACT_MODELS, Grasp, planar_pose, spring_axes
from compliance_planner.spatial import (
    axes_for, check_symmetric, negative_weight, Pose, rotation_from_quaternion,
    rotation_to_quaternion,
)
from compliance_planner.yaml_file import read_yaml, YamlFileError
import numpy as np

_TOP_KEYS = {'space', 'compliance_center', 'contacts', 'desired_stiffness', 'weights'}
_CONTACT_KEYS = {'name', 'hand', 'position', 'orientation', 'model', 'stiffness', 'bounds',
                 'force', 'finger', 'link_offset', 'normal'}
_CENTER_KEYS = {'position', 'orientation'}


def _vector(field: str, value, size: int, *, upper_bound: bool = False) -> np.ndarray:
    """
    Return a finite float vector of the given size, or raise naming the field.

    ``upper_bound``: ``.inf`` is taken too (no bound on that spring).
    """
    if isinstance(value, (str, bytes, dict, bool)) or value is None or (
            isinstance(value, (list, tuple)) and any(isinstance(v, bool) for v in value)):
        raise GraspFileError(field, f'expected a list of {size} numbers, got {value!r}')
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError:  # an integer beyond a double
        raise GraspFileError(field, 'holds a number too large for a double') from None
    except (TypeError, ValueError):
        raise GraspFileError(field, f'expected a list of {size} numbers, got {value!r}') from None
    if arr.ndim == 0:  # (a bare number where a list is meant: 'got ()' said nothing)
        raise GraspFileError(field, f'expected a list of {size} value{"s" if size != 1 else ""}'
                                    f', got the single number {value!r}')
    if arr.ndim != 1 or arr.size != size:
        got = arr.size if arr.ndim == 1 else 'a ' + ' x '.join(map(str, arr.shape)) + ' array'
        raise GraspFileError(field, f'expected {size} value{"s" if size != 1 else ""}, got '
                                    f'{got}')
    if not np.all(np.isfinite(arr) | (upper_bound & (arr == np.inf))):
        raise GraspFileError(field, 'holds a NaN or -inf' if upper_bound else 'holds a NaN or inf')
    return arr


def _scalar(field: str, value) -> float:
    """
    Return a finite float, or raise naming the field.

    A string that reads as a float is taken, as in lists: YAML 1.1 reads ``1e-1`` (no dot) as
    a string.
    """
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise GraspFileError(field, f'expected a number, got {value!r}') from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GraspFileError(field, f'expected a number, got {value!r}')
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer beyond a double
        raise GraspFileError(field, 'is a number too large for a double') from None
    if not finite:
        raise GraspFileError(field, 'is NaN or inf')
    return float(value)


def _reads_as_number(value) -> bool:
    """Return True for a number (a boolean too) or a string that reads as one (YAML 1.1)."""
    if isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return False
        return True
    return isinstance(value, numbers.Real)


def _shown(x: float) -> str:
    """Return x as %g when that reads back as x, else as its shortest exact repr."""
    text = f'{x:g}'
    return text if float(text) == x else repr(float(x))


def _shape_of(value) -> str:
    """Return what a value that should be a list of rows is, for a message."""
    if not isinstance(value, list):
        return f'{type(value).__name__} {value!r}'[:80]
    lengths = [len(r) if isinstance(r, list) else type(r).__name__ for r in value]
    return f'{len(value)} rows of ' + ', '.join(str(n) for n in lengths[:8]) + (
        ' ...' if len(lengths) > 8 else '')


def _matrix(field: str, value, n: int, *, symmetric: bool = True) -> np.ndarray:
    """Return an (n, n) finite (symmetric) matrix given as a list of rows."""
    if isinstance(value, list) and value and all(_reads_as_number(r) for r in value):
        # the node's flat layouts (n*n row-major, or the upper triangle) are topic layouts
        hint = f': write the {n}x{n} matrix as {n} rows of {n}'
        if n == 6 and len(value) == 21:  # (the node's layouts are of the 6x6 only)
            hint += (" (a grasp file has no upper-triangle layout; that is the node's "
                     'desired_stiffness topic and planner.weights)')
        raise GraspFileError(field, f'expected {n} rows of {n} numbers, got a flat list of '
                                    f'{len(value)} number{"s" if len(value) != 1 else ""}'
                                    f'{hint}')
    if not isinstance(value, list) or len(value) != n or not all(
            isinstance(r, list) and len(r) == n for r in value):
        raise GraspFileError(field, f'expected {n} rows of {n} numbers, got {_shape_of(value)}')
    if any(isinstance(v, bool) for r in value for v in r):  # (YAML true would be read as 1.0)
        raise GraspFileError(field, 'holds a value that is not a number (a boolean)')
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError:  # an integer beyond a double
        raise GraspFileError(field, 'holds a number too large for a double') from None
    except (TypeError, ValueError):
        raise GraspFileError(field, 'holds a value that is not a number') from None
    if not np.all(np.isfinite(arr)):
        raise GraspFileError(field, 'holds a NaN or inf')
    if symmetric:
        try:
            arr = check_symmetric(field, arr)
        except InputError as exc:
            raise GraspFileError(field, exc.problem) from None
    return arr


def _unknown(field: str, data: dict, known: set) -> None:
    """Raise for the first key of data that is not known."""
    for key in data:
        if key not in known:
            raise GraspFileError(f'{field}{key}' if not field else f'{field}.{key}',
                                 f'unknown key; known keys: {", ".join(sorted(known))}')


def _pose(field: str, data: dict, space: str, *, default_identity: bool = False) -> Pose:
    """Return the pose given by ``position`` and ``orientation`` of a mapping."""
    if space == 'planar':
        if 'position' not in data:
            raise GraspFileError(f'{field}.position', 'is required')
        p = _vector(f'{field}.position', data['position'], 2)
        angle = _scalar(f'{field}.orientation', data.get('orientation', 0.0))
        return planar_pose(p, angle)
    if 'position' not in data:
        raise GraspFileError(f'{field}.position', 'is required')
    p = _vector(f'{field}.position', data['position'], 3)
    q = data.get('orientation', [0.0, 0.0, 0.0, 1.0])
    if isinstance(q, (list, tuple)) and len(q) != 4:
        raise GraspFileError(f'{field}.orientation', f'expected a quaternion x, y, z, w (4 '
                                                     f'values), got {len(q)} values')
    q = _vector(f'{field}.orientation', q, 4)
    try:
        R = rotation_from_quaternion(f'{field}.orientation', q)
    except InputError as exc:
        raise GraspFileError(exc.field, exc.problem) from None
    return Pose(p, R)


def _check_spatial_positions(data: dict) -> None:
    """Raise, naming ``space``, when a grasp file without it gives planar positions."""
    center = data.get('compliance_center')
    items = [('compliance_center', center)] + [
        (f'contacts[{i}]', c) for i, c in enumerate(data.get('contacts') or ())
        if isinstance(data.get('contacts'), list)]
    for field, item in items:
        p = item.get('position') if isinstance(item, dict) else None
        if isinstance(p, (list, tuple)) and len(p) == 2:
            raise GraspFileError(f'{field}.position', 'expected 3 values, got 2 (space is '
                                                      'not given, so the grasp is spatial: a '
                                                      'planar grasp says space: planar)')


ContactResolver = Callable[[str, np.ndarray, np.ndarray], Pose]


def _finger_contact_pose(field: str, c: dict, space: str,
                         resolver: ContactResolver | None) -> Pose:
    """Return the pose of a contact given as ``{finger, link_offset, normal}``."""
    for key in ('position', 'orientation'):
        if key in c:
            raise GraspFileError(f'{field}.{key}',
                                 'give either a pose or finger/link_offset/normal, not both')
    if space != 'spatial':
        raise GraspFileError(f'{field}.finger', 'contacts on a finger link need a spatial grasp')
    for key in ('finger', 'link_offset', 'normal'):
        if key not in c:
            raise GraspFileError(f'{field}.{key}', 'is required for a contact given on a finger')
    finger = c['finger']
    if not isinstance(finger, str) or not finger:
        raise GraspFileError(f'{field}.finger', f'expected a finger name, got {finger!r}')
    offset = _vector(f'{field}.link_offset', c['link_offset'], 3)
    normal = _vector(f'{field}.normal', c['normal'], 3)
    if not np.linalg.norm(normal) > 1e-12:
        raise GraspFileError(f'{field}.normal', 'the inward normal must be nonzero')
    if resolver is None:
        raise GraspFileError(f'{field}.finger',
                             'contacts given on a finger link need a hand model '
                             '(--hand and --joint-positions)')
    try:
        return resolver(finger, offset, normal)
    except CompliancePlannerError as exc:
        raise GraspFileError(f'{field}.finger', str(exc)) from None


def grasp_from_dict(data, *, source: str = '<memory>',
                    contact_resolver: ContactResolver | None = None,
                    notes: list[str] | None = None) -> Grasp:
    """
    Build a grasp from the parsed YAML of a grasp file.

    A contact may be given on a finger instead of as a pose: ``{finger, link_offset, normal}``
    (the contact point and inward normal in the finger's tip-link frame); its name is the
    finger's (a ``name`` may repeat it, not differ: one contact per finger). Such contacts
    need ``contact_resolver(finger, link_offset, normal)`` returning the contact frame in the
    grasp's reference frame (the hand's base), e.g. from
    :meth:`~compliance_planner.finger_kinematics.HandModel.contact_frame_on_link` at given joint
    positions.

    :param data: the mapping of a grasp file.
    :param source: a name for error messages.
    :param contact_resolver: places contacts given on a finger (see above).
    :param notes: a list to append the frames the file leaves to their defaults to
        (:func:`frame_defaults`; the command line warns about them).
    :return: the grasp.
    :raises GraspFileError: naming the field and the problem.
    """
    if notes is not None and isinstance(data, dict):
        notes.extend(frame_defaults(data))
    if not isinstance(data, dict):
        raise GraspFileError('<top level>', 'a grasp file must be a mapping')
    _unknown('', data, _TOP_KEYS)
    space = data.get('space', 'spatial')
    if 'space' not in data:
        _check_spatial_positions(data)
    try:
        axes_for(space)
    except InputError:
        raise GraspFileError('space', f"expected 'spatial' or 'planar', got {space!r}") from None
    n = len(axes_for(space))
    origin = [0.0] * (2 if space == 'planar' else 3)
    center_data = data.get('compliance_center', {'position': origin})
    if not isinstance(center_data, dict):
        raise GraspFileError('compliance_center', 'expected a mapping')
    _unknown('compliance_center', center_data, _CENTER_KEYS)
    center = _pose('compliance_center', center_data, space)
    contacts_data = data.get('contacts')
    if not isinstance(contacts_data, list) or not contacts_data:
        raise GraspFileError('contacts', 'expected a non-empty list of contacts')
    contacts = []
    names = set()
    for i, c in enumerate(contacts_data):
        field = f'contacts[{i}]'
        if not isinstance(c, dict):
            raise GraspFileError(field, 'expected a mapping')
        _unknown(field, c, _CONTACT_KEYS)
        on_finger = 'finger' in c or 'link_offset' in c or 'normal' in c
        name = c.get('name', c.get('finger') if on_finger else None)
        if isinstance(name, (int, float)) and not isinstance(name, bool):
            raise GraspFileError(f'{field}.name', f'must be a string, got the number {name!r}: '
                                                  'quote it')
        if not isinstance(name, str) or not name:
            raise GraspFileError(f'{field}.name', 'is required and must be a non-empty string')
        if '.' in name:  # springs are named <contact>.<axis>: a.b.x would be ambiguous
            raise GraspFileError(f'{field}.name', f"must not contain '.' (the springs are "
                                                  f'named <contact>.<axis>), got {name!r}')
        if name in names:
            raise GraspFileError(f'{field}.name', f'duplicate contact name {name!r}')
        if on_finger and isinstance(c.get('finger'), str) and name != c['finger']:
            # the hand's commands find a contact's finger by its name: one contact per finger
            raise GraspFileError(f'{field}.name', f'a contact given on a finger is named after '
                                                  f"it: {name!r} for finger {c['finger']!r} "
                                                  '(leave name out)')
        names.add(name)
        model = c.get('model', 'point_with_friction')
        if model not in CONTACT_MODELS:
            raise GraspFileError(f'{field}.model',
                                 f'unknown model {model!r}; known: {", ".join(CONTACT_MODELS)}')
        try:
            axes = spring_axes(space, model)
        except InputError as exc:
            raise GraspFileError(f'{field}.model', exc.problem) from None
        if on_finger:
            pose = _finger_contact_pose(field, c, space, contact_resolver)
        else:
            pose = _pose(field, c, space)
        hand = c.get('hand')
        if hand is not None and not isinstance(hand, str):
            raise GraspFileError(f'{field}.hand', f'expected a string, got {hand!r}')
        stiffness = None
        if c.get('stiffness') is not None:
            stiffness = _vector(f'{field}.stiffness', c['stiffness'], len(axes))
            if np.any(stiffness < 0):
                raise GraspFileError(f'{field}.stiffness', 'a fixed stiffness must be >= 0')
        lower = upper = None
        if c.get('bounds') is not None:
            b = c['bounds']
            if not isinstance(b, dict):
                raise GraspFileError(f'{field}.bounds', 'expected {min: [...], max: [...]}')
            _unknown(f'{field}.bounds', b, {'min', 'max'})
            if 'min' in b:
                lower = _vector(f'{field}.bounds.min', b['min'], len(axes))
                if np.any(lower < 0):
                    raise GraspFileError(f'{field}.bounds.min', 'spring bounds must be >= 0')
            if 'max' in b:
                upper = _vector(f'{field}.bounds.max', b['max'], len(axes), upper_bound=True)
                lo = np.zeros(len(axes)) if lower is None else lower
                if np.any(upper < lo):
                    k = int(np.flatnonzero(upper < lo)[0])
                    raise GraspFileError(f'{field}.bounds.max', f'max must be >= min: max[{k}] '
                                         f'is {_shown(upper[k])}, min[{k}] is {_shown(lo[k])}')
        force = None
        if c.get('force') is not None:
            force = _vector(f'{field}.force', c['force'], 2 if space == 'planar' else 3)
        contacts.append(Contact(name=name, pose=pose, model=model, hand=hand,
                                stiffness=stiffness, lower=lower, upper=upper, force=force))
    desired = None
    if data.get('desired_stiffness') is not None:
        desired = _matrix('desired_stiffness', data['desired_stiffness'], n)
    weights = None
    if data.get('weights') is not None:
        weights = _matrix('weights', data['weights'], n)
        if np.any(weights < 0):
            raise GraspFileError('weights', negative_weight(weights, space))
    # contacts of several hands: hand by hand (in the order the hands first appear, each
    # hand's contacts in file order), so that B = [B_1 B_2 ...] (eq. 20)
    hands = list(dict.fromkeys(c.hand for c in contacts))
    contacts.sort(key=lambda c: hands.index(c.hand))
    return Grasp(space=space, center=center, contacts=tuple(contacts),
                 desired_stiffness=desired, weights=weights, source=source)


def frame_defaults(data: dict) -> list[str]:
    """
    Return a sentence for each frame a grasp file's mapping leaves to its default.

    A contact without ``orientation`` gets the reference frame's axes (spatial: its inward
    normal z along the reference z; planar: angle 0, x along the reference x), and a grasp
    without ``compliance_center`` is planned about the reference frame's origin: both are
    legal, and both change the plan when the author forgot them.
    """
    planar = data.get('space') == 'planar'
    out = []
    if 'compliance_center' not in data:
        out.append('compliance_center is not given: K_o is about the origin of the '
                   'reference frame of the grasp, with its axes')
    contacts = data.get('contacts')
    for i, c in enumerate(contacts if isinstance(contacts, list) else ()):
        if not isinstance(c, dict) or 'orientation' in c or 'finger' in c or 'normal' in c:
            continue
        name = c.get('name')
        which = f' (contact {name!r})' if isinstance(name, str) else ''
        axes = ('angle 0: inward normal x along the reference x' if planar
                else 'inward normal z along the reference z')
        out.append(f'contacts[{i}].orientation{which} is not given: the contact frame has the '
                   f'axes of the reference frame ({axes})')
    return out


def load_grasp(path: str | Path, *, contact_resolver: ContactResolver | None = None,
               notes: list[str] | None = None) -> Grasp:
    """
    Read a grasp file.

    :param path: path of a YAML grasp file.
    :param contact_resolver: places contacts given on a finger (see :func:`grasp_from_dict`).
    :param notes: a list to append the frames the file leaves to their defaults to.
    :return: the grasp.
    :raises GraspFileError: when the file cannot be read or a field is invalid.
    """
    path = Path(path)
    try:
        data = read_yaml(path)
    except YamlFileError as exc:
        raise GraspFileError(str(path), exc.reason) from None
    try:
        return grasp_from_dict(data, source=str(path), contact_resolver=contact_resolver,
                               notes=notes)
    except InputError as exc:  # a field: named with the file (a command reads several)
        raise GraspFileError(f'{path}: {exc.field}', exc.problem) from None


def grasp_to_dict(grasp: Grasp) -> dict:
    """
    Return the grasp-file mapping of a grasp (inverse of :func:`grasp_from_dict`).

    :param grasp: the grasp.
    :return: a mapping that :func:`grasp_from_dict` reads back to an equal grasp.
    """
    def pose(p: Pose) -> dict:
        if grasp.space == 'planar':
            angle = math.atan2(p.rotation[1, 0], p.rotation[0, 0])
            return {'position': p.position[:2].tolist(), 'orientation': angle}
        return {'position': p.position.tolist(),
                'orientation': rotation_to_quaternion(p.rotation).tolist()}

    out = {'space': grasp.space, 'compliance_center': pose(grasp.center), 'contacts': []}
    for c in grasp.contacts:
        entry = {'name': c.name, **pose(c.pose), 'model': c.model}
        if c.hand is not None:
            entry['hand'] = c.hand
        if c.stiffness is not None:
            entry['stiffness'] = np.asarray(c.stiffness).tolist()
        if c.lower is not None or c.upper is not None:
            entry['bounds'] = {}
            if c.lower is not None:
                entry['bounds']['min'] = np.asarray(c.lower).tolist()
            if c.upper is not None:
                entry['bounds']['max'] = np.asarray(c.upper).tolist()
        if c.force is not None:
            entry['force'] = np.asarray(c.force).tolist()
        out['contacts'].append(entry)
    if grasp.desired_stiffness is not None:
        out['desired_stiffness'] = grasp.desired_stiffness.tolist()
    if grasp.weights is not None:
        out['weights'] = grasp.weights.tolist()
    return out
