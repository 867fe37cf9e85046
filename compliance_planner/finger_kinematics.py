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
Finger kinematics from the hand's URDF: the only module of the package that imports Pinocchio.

A snake_case facade over Pinocchio (``pin``); every array it returns is a copy.

Symbols (for a finger of n joints):

- ``q``: the model's configuration vector, shape (nq,); ``theta``: a finger's joint angles,
  shape (n,), rad (m for a prismatic joint), in the configured joint order.
- ``J``: translational Jacobian of the contact point (a point fixed on the finger's distal
  link), expressed in the hand's base frame, shape (3, n), m/rad:
  ``dp_base_contact = J dtheta``. It is not the Jacobian of the tip frame's origin:
  ``J = J_lin - [R_base_tip r_tip]x J_ang`` with r_tip the contact point in the tip frame.
- ``H``: its derivative, shape (3, n, n), ``H[a, j, i] = dJ[a, j] / dtheta_i``.

Hand configuration (``config/allegro_right.yaml``; ``ros__parameters`` with dotted names):

- ``hand.urdf_path``: a file path, ``package://<pkg>/<path>`` or ``example-robot-data:<path>``
  (resolved by :func:`resolve_urdf_path`); ``hand.robot_description``: the URDF XML itself,
  used when ``hand.urdf_path`` is empty.
- ``hand.base_frame``: the link in which contacts are expressed (the grasp's reference frame).
- ``hand.fingers``: finger names (a contact's finger is the finger of the same name).
- ``hand.<finger>.joints``: ordered joint names, proximal first, each the child of the previous;
  ``hand.<finger>.tip_link``: the distal link, below the last joint through fixed joints only;
  ``hand.<finger>.contact_offset``: default contact point on the tip link, tip-link frame, m.
- ``limits.<finger>.joint_stiffness_max`` (N*m/rad per joint),
  ``limits.<finger>.joint_torque_max`` (N*m per joint; empty = URDF effort limits),
  ``limits.max_deflection`` (m), ``limits.fingertip_stiffness_max`` (N/m).
- ``gains.null_space_stiffness`` (N*m/rad), ``gains.free_space_joint_stiffness`` (N*m/rad),
  ``gains.singular_value_min`` (m/rad).

The model is built without geometry, so mesh paths in the URDF do not matter.
"""

from dataclasses import dataclass, field
import importlib.metadata
import math
import os
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from compliance_planner.errors import InputError, KinematicsModelError, ShapeError
from compliance_planner.spatial import FloatArray, Pose
from compliance_planner.yaml_file import node_parameters, read_yaml, YamlFileError
import numpy as np
import pinocchio as pin

#: Node name under which the hand parameters sit in a ``ros__parameters`` file.
NODE_NAME = 'compliance_planner'

#: Prefix of a URDF path inside the example-robot-data share directory.
EXAMPLE_ROBOT_DATA_PREFIX = 'example-robot-data:'

_DEFAULT_LIMITS = {
    'limits.max_deflection': 0.01,
    'limits.fingertip_stiffness_max': 2000.0,
}
_DEFAULT_GAINS = {
    'gains.null_space_stiffness': 0.05,
    'gains.free_space_joint_stiffness': 0.5,
    'gains.singular_value_min': 0.005,
}


@dataclass(frozen=True)
class FingerConfig:
    """
    One finger of a hand configuration.

    :ivar name: finger name; a contact of the same name belongs to this finger.
    :ivar joints: joint names, proximal first.
    :ivar tip_link: the distal link.
    :ivar contact_offset: default contact point on the tip link, tip-link frame, shape (3,), m.
    :ivar joint_stiffness_max: per-joint stiffness limit, shape (n,), N*m/rad.
    :ivar joint_torque_max: per-joint torque limit, shape (n,), N*m, or None for the URDF's
        effort limits.
    """

    name: str
    joints: tuple[str, ...]
    tip_link: str
    contact_offset: FloatArray
    joint_stiffness_max: FloatArray
    joint_torque_max: FloatArray | None = None

    def __eq__(self, other: object) -> bool:
        """Compare field by field (arrays by value)."""
        if not isinstance(other, FingerConfig):
            return NotImplemented
        return (self.name == other.name and self.joints == other.joints
                and self.tip_link == other.tip_link
                and np.array_equal(self.contact_offset, other.contact_offset)
                and np.array_equal(self.joint_stiffness_max, other.joint_stiffness_max)
                and (self.joint_torque_max is None) == (other.joint_torque_max is None)
                and (self.joint_torque_max is None
                     or np.array_equal(self.joint_torque_max, other.joint_torque_max)))

    __hash__ = None


@dataclass(frozen=True)
class HandConfig:
    """
    A hand: URDF source, base frame, fingers, limits and gain settings.

    :ivar base_frame: link in which contacts and fingertip stiffness are expressed.
    :ivar fingers: the fingers, in the order of ``hand.fingers``.
    :ivar urdf_path: URDF location (see :func:`resolve_urdf_path`), or '' to use
        ``robot_description``.
    :ivar robot_description: URDF XML, used when ``urdf_path`` is empty.
    :ivar max_deflection: largest fingertip deflection the torque limits must allow, m.
    :ivar fingertip_stiffness_max: cap on every spring, N/m.
    :ivar null_space_stiffness: joint stiffness in a redundant finger's null space, N*m/rad.
    :ivar free_space_joint_stiffness: joint stiffness of a finger without contact, N*m/rad.
    :ivar singular_value_min: singular values of J below this count as lost directions, m/rad.
    :ivar source: where the configuration came from (for messages).
    :ivar base_dir: directory against which a relative ``urdf_path`` is resolved.
    """

    base_frame: str
    fingers: tuple[FingerConfig, ...]
    urdf_path: str = ''
    robot_description: str = ''
    max_deflection: float = _DEFAULT_LIMITS['limits.max_deflection']
    fingertip_stiffness_max: float = _DEFAULT_LIMITS['limits.fingertip_stiffness_max']
    null_space_stiffness: float = _DEFAULT_GAINS['gains.null_space_stiffness']
    free_space_joint_stiffness: float = _DEFAULT_GAINS['gains.free_space_joint_stiffness']
    singular_value_min: float = _DEFAULT_GAINS['gains.singular_value_min']
    source: str = field(default='<memory>', compare=False)
    base_dir: str | None = field(default=None, compare=False)

    @property
    def finger_names(self) -> tuple[str, ...]:
        """Return the finger names, in order."""
        return tuple(f.name for f in self.fingers)

    def finger(self, name: str) -> FingerConfig:
        """
        Return the finger of this name.

        :raises InputError: if there is none.
        """
        for f in self.fingers:
            if f.name == name:
                return f
        raise InputError('finger', f'no finger named {name!r}; fingers: '
                                   f'{", ".join(self.finger_names)}')


def flatten_parameters(tree: Mapping, prefix: str = '') -> dict[str, object]:
    """
    Flatten nested parameter mappings into dotted names, as rclpy gives them.

    :param tree: e.g. ``{'hand': {'index': {'joints': [...]}}}``.
    :param prefix: prefix for every name.
    :return: e.g. ``{'hand.index.joints': [...]}``.
    """
    out: dict[str, object] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten_parameters(value, name + '.'))
        else:
            out[name] = value
    return out


def _param_str(params: Mapping, name: str, source: str, *, default: str | None = None) -> str:
    value = params.get(name, default)
    if value is None:
        raise KinematicsModelError(f'{source}: parameter {name!r} is required')
    if not isinstance(value, str):
        raise KinematicsModelError(f'{source}: parameter {name!r} must be a string, '
                                   f'got {value!r}')
    return value


def _param_float(params: Mapping, name: str, source: str, default: float) -> float:
    value = params.get(name, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise KinematicsModelError(f'{source}: parameter {name!r} must be a number, '
                                   f'got {value!r}')
    value = float(value)
    if not np.isfinite(value) or value < 0.0:
        raise KinematicsModelError(f'{source}: parameter {name!r} must be finite and >= 0, '
                                   f'got {value}')
    return value


def _param_vector(params: Mapping, name: str, source: str, size: int | None,
                  default=None) -> FloatArray | None:
    value = params.get(name, default)
    if value is None:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [float(value)] * (size or 1)
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise KinematicsModelError(f'{source}: parameter {name!r} must be a list of numbers, '
                                   f'got {value!r}') from None
    if v.size == 0:
        return None
    if size is not None and v.size != size:
        raise KinematicsModelError(f'{source}: parameter {name!r} needs {size} values, '
                                   f'got {v.size}')
    if not np.all(np.isfinite(v)):
        raise KinematicsModelError(f'{source}: parameter {name!r} has a non-finite value')
    return v


def hand_config_from_parameters(params: Mapping[str, object], *, source: str = '<parameters>',
                                base_dir: str | None = None) -> HandConfig:
    """
    Build a hand configuration from flat parameters (``'hand.index.joints'`` style names).

    This is the loader shared by the node (``rclpy`` parameters) and the command line (YAML).
    Nested mappings are flattened first, so ``{'hand': {...}}`` works too.

    :param params: parameter name -> value.
    :param source: name for error messages.
    :param base_dir: directory against which a relative ``hand.urdf_path`` is resolved.
    :return: the configuration (not yet checked against a model: see :class:`HandModel`).
    :raises KinematicsModelError: naming the parameter and the problem.
    """
    params = flatten_parameters(params)
    fingers_value = params.get('hand.fingers')
    if (not isinstance(fingers_value, (list, tuple)) or not fingers_value
            or not all(isinstance(f, str) and f for f in fingers_value)):
        raise KinematicsModelError(f'{source}: parameter hand.fingers must be a non-empty list '
                                   f'of finger names, got {fingers_value!r}')
    if len(set(fingers_value)) != len(fingers_value):
        raise KinematicsModelError(f'{source}: hand.fingers names a finger twice: '
                                   f'{list(fingers_value)}')
    fingers = []
    for name in fingers_value:
        joints = params.get(f'hand.{name}.joints')
        if (not isinstance(joints, (list, tuple)) or not joints
                or not all(isinstance(j, str) and j for j in joints)):
            raise KinematicsModelError(f'{source}: finger {name!r}: parameter hand.{name}.joints '
                                       f'must be a non-empty list of joint names, got {joints!r}')
        n = len(joints)
        tip = _param_str(params, f'hand.{name}.tip_link', source)
        offset = _param_vector(params, f'hand.{name}.contact_offset', source, 3, [0.0] * 3)
        k_max = _param_vector(params, f'limits.{name}.joint_stiffness_max', source, n)
        if k_max is None:
            raise KinematicsModelError(f'{source}: finger {name!r}: parameter '
                                       f'limits.{name}.joint_stiffness_max is required')
        tau_max = _param_vector(params, f'limits.{name}.joint_torque_max', source, n)
        for what, v in (('joint_stiffness_max', k_max), ('joint_torque_max', tau_max)):
            if v is not None and np.any(v <= 0.0):
                raise KinematicsModelError(f'{source}: finger {name!r}: limits.{name}.{what} '
                                           f'must be > 0, got {v.tolist()}')
        fingers.append(FingerConfig(name=name, joints=tuple(joints), tip_link=tip,
                                    contact_offset=np.zeros(3) if offset is None else offset,
                                    joint_stiffness_max=k_max, joint_torque_max=tau_max))
    urdf_path = _param_str(params, 'hand.urdf_path', source, default='')
    description = _param_str(params, 'hand.robot_description', source, default='')
    if not urdf_path and not description:
        raise KinematicsModelError(f'{source}: give hand.urdf_path or hand.robot_description')
    values = {k: _param_float(params, k, source, d)
              for k, d in {**_DEFAULT_LIMITS, **_DEFAULT_GAINS}.items()}
    if values['limits.max_deflection'] <= 0.0:
        raise KinematicsModelError(f'{source}: limits.max_deflection must be > 0')
    return HandConfig(
        base_frame=_param_str(params, 'hand.base_frame', source), fingers=tuple(fingers),
        urdf_path=urdf_path, robot_description=description,
        max_deflection=values['limits.max_deflection'],
        fingertip_stiffness_max=values['limits.fingertip_stiffness_max'],
        null_space_stiffness=values['gains.null_space_stiffness'],
        free_space_joint_stiffness=values['gains.free_space_joint_stiffness'],
        singular_value_min=values['gains.singular_value_min'],
        source=source, base_dir=base_dir)


def load_hand_config(path: str | Path, *, node_name: str = NODE_NAME) -> HandConfig:
    """
    Read a hand configuration from a ``ros__parameters`` YAML file.

    The file is ``<node_name>: {ros__parameters: {hand: ..., limits: ..., gains: ...}}``,
    its node keys read as the node reads them (:func:`~compliance_planner.yaml_file.node_keys`:
    ``/**`` and ``<node_name>`` merged, or the one key of a namespaced node); other parameter
    groups are ignored.

    :param path: the YAML file.
    :param node_name: the node key to read.
    :return: the configuration.
    :raises KinematicsModelError: when the file cannot be read or is invalid.
    """
    path = Path(path)
    try:
        params = node_parameters(read_yaml(path) or {}, node_name)
    except YamlFileError as exc:
        raise KinematicsModelError(f'{path}: {exc.reason}') from None
    return hand_config_from_parameters(params, source=str(path),
                                       base_dir=str(path.resolve().parent))


def _share_directories(package: str) -> list[Path]:
    """Return candidate share directories of a package (ament index, cmeel, prefixes)."""
    out: list[Path] = []
    try:  # a sourced ROS installation
        from ament_index_python.packages import get_package_share_directory
        out.append(Path(get_package_share_directory(package)))
    except Exception:  # noqa: B902 - not installed, or not an ament package
        pass
    for dist in (package, package.replace('-', '_')):
        try:
            d = importlib.metadata.distribution(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
        out.append(Path(str(d.locate_file(f'cmeel.prefix/share/{package}'))))
        out.append(Path(str(d.locate_file(f'share/{package}'))))
    for var in ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        for prefix in os.environ.get(var, '').split(os.pathsep):
            if prefix:
                out.append(Path(prefix) / 'share' / package)
    for var in ('ROS_PACKAGE_PATH',):
        for prefix in os.environ.get(var, '').split(os.pathsep):
            if prefix:
                out.append(Path(prefix) / package)
    return out


def resolve_urdf_path(path: str, *, base_dir: str | None = None) -> Path:
    """
    Resolve a URDF location to an existing file.

    Accepted forms: ``package://<package>/<relative path>`` (looked up in the ament index, the
    package's installed distribution and its cmeel prefix, then ``AMENT_PREFIX_PATH``,
    ``CMAKE_PREFIX_PATH`` and ``ROS_PACKAGE_PATH``); ``example-robot-data:<relative path>``
    (short for ``package://example-robot-data/<relative path>``); an absolute path; a path
    relative to ``base_dir`` (the configuration file's directory) or to the working directory.

    :param path: the location.
    :param base_dir: directory for relative paths.
    :return: the file's path.
    :raises KinematicsModelError: when no file is found (the message lists where it looked).
    """
    if path.startswith(EXAMPLE_ROBOT_DATA_PREFIX):
        path = 'package://example-robot-data/' + path[len(EXAMPLE_ROBOT_DATA_PREFIX):].lstrip('/')
    if path.startswith('file://'):  # a file URI (robot_state_publisher takes them too)
        path = path[len('file://'):]
    tried: list[Path] = []
    if path.startswith('package://'):
        package, _, rel = path[len('package://'):].partition('/')
        for share in _share_directories(package):
            tried.append(share / rel)
        if not tried:
            raise KinematicsModelError(
                f'URDF {path!r}: package {package!r} not found: not in the ament index, no '
                'installed Python distribution of that name, and AMENT_PREFIX_PATH, '
                'CMAKE_PREFIX_PATH and ROS_PACKAGE_PATH name no directory for it (set one, '
                f'e.g. AMENT_PREFIX_PATH=<prefix> with <prefix>/share/{package}, or give a '
                'file path)')
    else:
        p = Path(os.path.expanduser(path))
        if p.is_absolute():
            tried.append(p)
        else:
            if base_dir is not None:
                tried.append(Path(base_dir) / p)
            tried.append(Path.cwd() / p)
    for candidate in tried:
        if candidate.is_file():
            return candidate
    looked = dict.fromkeys(str(t) for t in tried)  # each place once, in the order tried
    hint = ''
    if not path.startswith('package://') and not Path(os.path.expanduser(path)).is_absolute():
        hint = (" (a relative path is taken from the configuration file's directory when a "
                'command reads the file, --hand; from the working directory, '
                f'{Path.cwd()}, for the node and for flat parameters: give an absolute path '
                'or package:// to have one meaning)')
    raise KinematicsModelError(f'URDF {path!r} not found; looked in: '
                               + (', '.join(looked) or 'nowhere') + hint)


def _is_prismatic(joint) -> bool:
    """Return True for a Pinocchio prismatic joint (``JointModelPX/PY/PZ``, unaligned)."""
    name = joint.shortname()
    return name in ('JointModelPX', 'JointModelPY', 'JointModelPZ') or 'Prismatic' in name


@dataclass(frozen=True)
class _Finger:
    """Resolved indices of one finger in the Pinocchio model."""

    config: FingerConfig
    joint_ids: tuple[int, ...]
    idx_v: FloatArray
    tip_frame_id: int
    effort_limit: FloatArray
    block: tuple  # np.ix_(idx_v, idx_v): the finger's block of a (nv, nv) matrix


#: m beyond the length of a finger's last link that a contact on that link may lie from its
#: last joint (:meth:`HandModel.contact_reach`).
CONTACT_REACH_MARGIN_M = 0.02

#: How far outside its URDF range (a fraction of the range) a joint position is named by
#: :meth:`HandModel.joint_limit_violations`: encoders read a little beyond the limits.
JOINT_LIMIT_MARGIN = 0.05


class HandModel:
    """
    A hand's kinematic model (Pinocchio, no geometry) checked against its configuration.

    Stateful like Pinocchio's Data: :meth:`update` computes the kinematics for a configuration;
    the queries that follow (:meth:`frame_placement`, :meth:`contact_jacobian`, ...) use it.

    Example::

        hand = load_hand('config/allegro_right.yaml')
        hand.update(hand.configuration({'joint_1.0': 0.4}))
        p = hand.tip_position('index')          # base frame, m
        J = hand.contact_jacobian('index', p)   # (3, 4), base frame, m/rad
    """

    def __init__(self, config: HandConfig, model: 'pin.Model') -> None:
        """
        Wrap a Pinocchio model and check the configuration against it.

        :param config: the hand configuration.
        :param model: a Pinocchio model of the hand.
        :raises KinematicsModelError: naming the unknown joint or link, the joint used by two
            fingers, or the finger whose chain does not end at its tip link.
        """
        self._config = config
        self._model = model
        self._data = model.createData()
        self._base_id = self._frame_id(config.base_frame, 'base frame')
        self._q = pin.neutral(model)
        self._joint_slots: dict[str, tuple[int, int, int]] | None = None  # see configuration
        self._limit_checks: list | None = None  # see joint_limit_violations
        self._neutral: FloatArray | None = None
        self._hessians_ready = False
        self._inertia = None
        self._jacobians = {}
        self._reach: dict[str, tuple[int, float]] = {}  # contact_reach: (joint frame, reach)
        owner: dict[str, str] = {}
        fingers = {}
        self._unlisted: dict[str, tuple[str, ...]] = {}
        base_support = self._support(model.frames[self._base_id].parentJoint)
        for f in config.fingers:
            ids = []
            for j in f.joints:
                if not model.existJointName(j):
                    if model.existFrame(j) and (model.frames[model.getFrameId(j)].type
                                                == pin.FrameType.FIXED_JOINT):
                        raise KinematicsModelError(
                            f'finger {f.name!r}: joint {j!r} is a fixed joint in the URDF: '
                            'list only the moving joints (a fixed joint moves nothing)')
                    raise KinematicsModelError(f'finger {f.name!r}: unknown joint {j!r} '
                                               'in the URDF')
                if j in owner:
                    raise KinematicsModelError(f'joint {j!r} is in two fingers: '
                                               f'{owner[j]!r} and {f.name!r}')
                owner[j] = f.name
                jid = model.getJointId(j)
                if model.joints[jid].nv != 1:
                    raise KinematicsModelError(f'finger {f.name!r}: joint {j!r} has '
                                               f'{model.joints[jid].nv} degrees of freedom; '
                                               'finger joints must have one')
                if jid in base_support:
                    raise KinematicsModelError(f'finger {f.name!r}: joint {j!r} moves the base '
                                               f'frame {config.base_frame!r}')
                ids.append(jid)
            for a, b in zip(ids, ids[1:]):
                if model.parents[b] != a:
                    raise KinematicsModelError(
                        f'finger {f.name!r}: joint {model.names[b]!r} is not the child of '
                        f'{model.names[a]!r}; list the joints of one chain, proximal first')
            tip_id = self._frame_id(f.tip_link, f'tip link of finger {f.name!r}')
            tip_joint = model.frames[tip_id].parentJoint
            if tip_joint != ids[-1]:
                below = model.names[tip_joint] if tip_joint > 0 else 'no joint (the root)'
                raise KinematicsModelError(
                    f'finger {f.name!r}: the chain does not end at tip link {f.tip_link!r}: '
                    f'its last joint is {f.joints[-1]!r} but the tip link moves with {below}')
            # joints that move the tip relative to the base frame and are in no finger's list
            unlisted = sorted(self._support(tip_joint) - base_support - set(ids))
            if unlisted:
                self._unlisted[f.name] = tuple(model.names[j] for j in unlisted)
            effort = np.array([model.effortLimit[model.joints[j].idx_v] for j in ids])
            idx_v = np.array([model.joints[j].idx_v for j in ids])
            fingers[f.name] = _Finger(f, tuple(ids), idx_v, tip_id, effort,
                                      np.ix_(idx_v, idx_v))
        self._fingers = MappingProxyType(fingers)
        # a base frame on no joint (the usual palm) does not move: place it once
        self._base_fixed = False
        self.update(self._q)
        self._base_fixed = model.frames[self._base_id].parentJoint == 0
        self._base_identity = bool(self._base_fixed and np.array_equal(self._R_w_b, np.eye(3))
                                   and not np.any(self._p_w_b))
        self._R_w_b = np.array(self._R_w_b)
        self._p_w_b = np.array(self._p_w_b)

    def _frame_id(self, name: str, what: str) -> int:
        if not self._model.existFrame(name):
            raise KinematicsModelError(f'{what}: unknown link or frame {name!r} in the URDF')
        return self._model.getFrameId(name)

    def _support(self, joint_id: int) -> set[int]:
        out = set()
        while joint_id > 0:
            out.add(joint_id)
            joint_id = self._model.parents[joint_id]
        return out

    # --- construction -------------------------------------------------------------------

    @classmethod
    def from_config(cls, config: HandConfig, *, robot_description: str | None = None
                    ) -> 'HandModel':
        """
        Build the model of a configuration (URDF file, or the XML string).

        :param config: the configuration.
        :param robot_description: URDF XML overriding the configuration's source.
        :return: the hand model.
        :raises KinematicsModelError: when the URDF cannot be found or parsed, or does not
            match the configuration.
        """
        xml = robot_description or ''
        if not xml and config.urdf_path:
            path = resolve_urdf_path(config.urdf_path, base_dir=config.base_dir)
            try:
                model = pin.buildModelFromUrdf(str(path))
            except (RuntimeError, ValueError) as exc:
                raise KinematicsModelError(f'URDF {path}: {exc}') from None
            return cls(config, model)
        xml = xml or config.robot_description
        try:
            model = pin.buildModelFromXML(xml)
        except (RuntimeError, ValueError) as exc:
            raise KinematicsModelError(f'robot_description: {exc}') from None
        return cls(config, model)

    # --- descriptive --------------------------------------------------------------------

    @property
    def config(self) -> HandConfig:
        """Return the configuration."""
        return self._config

    @property
    def base_frame(self) -> str:
        """Return the base frame's name."""
        return self._config.base_frame

    @property
    def finger_names(self) -> tuple[str, ...]:
        """Return the finger names, in configuration order."""
        return self._config.finger_names

    @property
    def nq(self) -> int:
        """Return the size of the configuration vector q."""
        return int(self._model.nq)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Return every joint of the model except the universe, in model order."""
        return tuple(self._model.names[1:])

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Return every frame (links, joints, fixed joints) of the model."""
        return tuple(f.name for f in self._model.frames)

    def finger(self, name: str) -> FingerConfig:
        """
        Return a finger's configuration.

        :raises InputError: for an unknown finger.
        """
        return self._finger(name).config

    def _finger(self, name: str) -> _Finger:
        try:
            return self._fingers[name]
        except KeyError:
            raise InputError('finger', f'no finger named {name!r}; fingers: '
                                       f'{", ".join(self.finger_names)}') from None

    def effort_limits(self, finger: str) -> FloatArray:
        """
        Return the URDF effort limits of a finger's joints.

        :param finger: finger name.
        :return: shape (n,), N*m (N for a prismatic joint).
        """
        return self._finger(finger).effort_limit.copy()

    def joint_torque_max(self, finger: str) -> FloatArray:
        """
        Return a finger's torque limits: the configuration's, else the URDF effort limits.

        :param finger: finger name.
        :return: shape (n,), N*m.
        :raises KinematicsModelError: for URDF effort limits that are no limits (a joint
            without ``<limit effort=...>``: inf; or 0) where the configuration gives none.
        """
        f = self._finger(finger)
        tau = f.config.joint_torque_max
        if tau is not None:
            return tau.copy()
        unusable = [f'{j} ({e:g})' for j, e in zip(f.config.joints, f.effort_limit)
                    if not (math.isfinite(e) and e > 0.0)]
        if unusable:
            raise KinematicsModelError(
                f'finger {finger!r}: no usable effort limit in the URDF for '
                f'{", ".join(unusable)} (a joint without <limit effort=...>, or effort 0); set '
                f'limits.{finger}.joint_torque_max, N*m, one per joint')
        return f.effort_limit.copy()

    # --- configuration ------------------------------------------------------------------

    def configuration(self, joint_positions: Mapping[str, float], *,
                      require_fingers: bool = True, ignore_unknown: bool = False) -> FloatArray:
        """
        Build q from joint name -> position; other joints stay at the model's neutral value.

        :param joint_positions: joint name -> rad (m for a prismatic joint).
        :param require_fingers: raise when a finger joint has no position.
        :param ignore_unknown: skip names that are not joints of the model (a JointState with
            arm joints) instead of raising.
        :return: q, shape (nq,).
        :raises InputError: for an unknown joint, a non-finite value or a missing finger joint.
        """
        slots = self._joint_slots
        if slots is None:  # name -> (idx_q, nq, nv) of every joint of the model, once
            model = self._model
            slots = self._joint_slots = {
                name: (joint.idx_q, joint.nq, joint.nv)
                for name, joint in zip(model.names, model.joints) if name != 'universe'}
            self._neutral = pin.neutral(model)
        q = self._neutral.copy()
        for name, value in joint_positions.items():
            slot = slots.get(name)
            if slot is None:
                if ignore_unknown:
                    continue
                raise InputError('joint_positions', f'unknown joint {name!r}')
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise InputError(f'joint_positions.{name}', f'expected a number, got {value!r}'
                                 ) from None
            if not math.isfinite(v):
                raise InputError(f'joint_positions.{name}', 'value is not finite')
            idx_q, nq, nv = slot
            if nq == 1:
                q[idx_q] = v
            elif nq == 2 and nv == 1:  # continuous joint: (cos, sin)
                q[idx_q:idx_q + 2] = (np.cos(v), np.sin(v))
            else:
                raise InputError(f'joint_positions.{name}',
                                 f'joint has {nv} degrees of freedom; give only 1-DoF joints')
        if require_fingers:
            missing = [j for f in self._config.fingers for j in f.joints
                       if j not in joint_positions]
            if missing:
                raise InputError('joint_positions', f'no position for finger joints: '
                                                    f'{", ".join(missing)}')
        return q

    def joint_units(self, finger: str) -> tuple[str, ...]:
        """Return each joint's unit of a finger, ``rad`` (revolute) or ``m`` (prismatic)."""
        f = self._fingers[self.finger(finger).name]
        return tuple('m' if _is_prismatic(self._model.joints[j]) else 'rad'
                     for j in f.joint_ids)

    def configuration_warnings(self) -> list[str]:
        """
        Return what the configuration leaves out that moves a fingertip, as sentences.

        A joint between the base frame and a finger's tip that no finger lists (its proximal
        joint left out, say) stays where q puts it: the Jacobian and the gains ignore it, so
        the fingertip is rigid along what that joint would move. Nothing here is an error: a
        locked or passive joint may be meant.
        """
        return [f'finger {f!r}: joint{"s" if len(js) > 1 else ""} {", ".join(map(repr, js))} '
                f'move{"" if len(js) > 1 else "s"} its tip relative to the base frame '
                f'{self._config.base_frame!r} but {"are" if len(js) > 1 else "is"} not in '
                'hand.' + f + '.joints: the Jacobian and the gains leave '
                + ('them' if len(js) > 1 else 'it') + ' out (held where the joint positions '
                'put ' + ('them' if len(js) > 1 else 'it') + ')'
                for f, js in self._unlisted.items()]

    def joint_limit_violations(self, q: FloatArray | None = None) -> list[str]:
        """
        Return the finger joints of q outside their URDF position range, as sentences.

        A joint more than :data:`JOINT_LIMIT_MARGIN` of its range outside ``[lower, upper]``
        is named with its value and range (e.g. positions given in degrees). Joints without a
        finite, nonempty range (continuous, or lower = upper, as some URDFs write "no limits")
        are never named. Nothing here rejects the posture: the kinematics at q are still well
        defined.

        :param q: configuration, shape (nq,); default the last :meth:`update`'s.
        :return: e.g. ``['joint_15.0 = 40 rad is outside its URDF range [-0.162, 1.719] rad
            (radians expected)']``, in finger order; empty when every joint is in range.
        """
        checks = self._limit_checks
        if checks is None:  # (name, idx_q, lower, upper, margin, unit) of each finger joint
            model = self._model
            checks = []
            for f in self._config.fingers:
                for j, jid in zip(f.joints, self._fingers[f.name].joint_ids):
                    joint = model.joints[jid]
                    lo = float(model.lowerPositionLimit[joint.idx_q])
                    hi = float(model.upperPositionLimit[joint.idx_q])
                    if joint.nq != 1 or not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
                        continue
                    unit = 'm' if _is_prismatic(joint) else 'rad'
                    checks.append((j, joint.idx_q, lo, hi, JOINT_LIMIT_MARGIN * (hi - lo), unit))
            self._limit_checks = checks
        q = self._q if q is None else np.asarray(q, dtype=float)
        out = []
        for name, i, lo, hi, margin, unit in checks:
            v = float(q[i])
            if v < lo - margin or v > hi + margin:
                expected = 'radians' if unit == 'rad' else 'metres'
                out.append(f'{name} = {v:.6g} {unit} is outside its URDF range '
                           f'[{lo:.4g}, {hi:.4g}] {unit} ({expected} expected)')
        return out

    def update(self, q: FloatArray) -> None:
        """
        Compute frame placements and joint Jacobians at q (Pinocchio forward kinematics).

        :param q: configuration, shape (nq,).
        :raises ShapeError: if q has the wrong size.
        :raises InputError: if q holds a NaN or inf (named by its index); the model keeps
            the configuration it had.
        """
        q = np.array(q, dtype=float)
        if q.shape != (self._model.nq,):
            raise ShapeError('q', f'({self._model.nq},)', str(q.shape))
        if not math.isfinite(float(np.sum(q))) and not np.isfinite(q).all():
            i = int(np.flatnonzero(~np.isfinite(q))[0])
            raise InputError(f'q[{i}]', f'non-finite value {q[i]}')
        self._q = q
        pin.computeJointJacobians(self._model, self._data, q)
        pin.updateFramePlacements(self._model, self._data)
        self._hessians_ready = False
        self._inertia = None
        self._jacobians = {}
        if not self._base_fixed:
            oMb = self._data.oMf[self._base_id]
            self._R_w_b = oMb.rotation
            self._p_w_b = oMb.translation

    @property
    def q(self) -> FloatArray:
        """Return the configuration of the last :meth:`update`."""
        return self._q.copy()

    def finger_positions(self, finger: str, q: FloatArray | None = None) -> FloatArray:
        """
        Return a finger's joint positions theta from q (default the last update's).

        A continuous joint's two slots of q, ``(cos, sin)``, give its angle in (-pi, pi].

        :return: shape (n,).
        """
        f = self._finger(finger)
        q = self._q if q is None else np.asarray(q, dtype=float)
        out = []
        for j in f.joint_ids:
            joint = self._model.joints[j]
            i = joint.idx_q
            out.append(math.atan2(q[i + 1], q[i]) if joint.nq == 2 else q[i])
        return np.array(out, dtype=float)

    # --- placements ---------------------------------------------------------------------

    def frame_placement(self, frame: str) -> Pose:
        """
        Return T_base_frame, the placement of any frame of the model in the base frame.

        :param frame: a link, joint or fixed-joint frame name.
        :return: the pose (position m, rotation) in the base frame.
        :raises InputError: for an unknown frame.
        """
        if not self._model.existFrame(frame):
            raise InputError('frame', f'unknown frame {frame!r}')
        oMf = self._data.oMf[self._model.getFrameId(frame)]
        R_b_w = self._R_w_b.T
        return Pose(R_b_w @ (oMf.translation - self._p_w_b), R_b_w @ oMf.rotation)

    def frame_placements(self) -> dict[str, Pose]:
        """
        Return T_base_frame for every frame of the model.

        :return: frame name -> pose in the base frame.
        """
        R_b_w = self._R_w_b.T
        out = {}
        for frame, oMf in zip(self._model.frames, self._data.oMf):
            out[frame.name] = Pose(R_b_w @ (oMf.translation - self._p_w_b),
                                   R_b_w @ oMf.rotation)
        return out

    def point_in_base(self, link: str, offset_link: FloatArray) -> FloatArray:
        """
        Return a point given as "this link, this offset" in the base frame.

        :param link: the link (e.g. the one a tactile sensor reports).
        :param offset_link: the point in the link's frame, shape (3,), m.
        :return: p_base_point, shape (3,), m.
        """
        r = _vector3('offset_link', offset_link)
        T = self.frame_placement(link)
        return T.position + T.rotation @ r

    def contact_frame_on_link(self, link: str, offset_link: FloatArray,
                              normal_link: FloatArray) -> Pose:
        """
        Return the contact frame of a contact given on a link, in the base frame.

        The contact frame's origin is the point, its z axis the inward normal (both given in the
        link's frame); its x axis is the link's x axis made perpendicular to z (the link's y
        axis when x is within 10 degrees of the normal), and y = z x x. The springs' axes
        therefore turn with the link, deterministically.

        :param link: the link that touches (usually a finger's tip link).
        :param offset_link: contact point in the link's frame, shape (3,), m.
        :param normal_link: inward normal in the link's frame, shape (3,), any nonzero length.
        :return: T_base_contact.
        :raises InputError: if the normal is zero or not finite.
        """
        n = _vector3('normal_link', normal_link)
        length = float(np.linalg.norm(n))
        if not length > 1e-12:
            raise InputError('normal', f'the contact normal must be nonzero, got {n.tolist()}')
        T = self.frame_placement(link)
        z = T.rotation @ (n / length)
        hint = T.rotation[:, 0] if abs(T.rotation[:, 0] @ z) < np.cos(np.radians(10.0)) else (
            T.rotation[:, 1])
        x = hint - (hint @ z) * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return Pose(T.position + T.rotation @ _vector3('offset_link', offset_link),
                    np.column_stack([x, y, z]))

    def tip_placement(self, finger: str) -> Pose:
        """Return T_base_tip of a finger's tip link."""
        return self.frame_placement(self._finger(finger).config.tip_link)

    def tip_position(self, finger: str) -> FloatArray:
        """Return the finger's default contact point (tip link + contact_offset), base frame, m."""
        f = self._finger(finger).config
        return self.point_in_base(f.tip_link, f.contact_offset)

    def contact_reach(self, finger: str, point_base: FloatArray) -> tuple[float, float]:
        """
        Return (distance, reach): of a contact point from the finger's last joint, m.

        ``reach`` is as far as a point on the finger's last link can be from that joint: the
        longest of the joint's distances to the tip-link origin and to the default contact
        point (``contact_offset``) and of the link before it (joint to joint: a tip link that
        is the distal link itself has its origin at the joint), plus
        :data:`CONTACT_REACH_MARGIN_M` (the link's thickness, a fingertip's radius); rigid
        links, so any configuration. A contact farther than that is not on the finger at the
        current joint positions (a grasp of another posture, positions in another frame), and
        the Jacobian there is that of a point fixed far off the tip link.

        :param finger: finger name.
        :param point_base: the contact point, base frame, m; after :meth:`update`.
        """
        cached = self._reach.get(finger)
        if cached is None:  # (the kinematics computed once: any configuration)
            joints = self._finger(finger).config.joints
            joint = self.frame_placement(joints[-1]).position
            lengths = [np.linalg.norm(joint - self.tip_placement(finger).position),
                       np.linalg.norm(joint - self.tip_position(finger))]
            if len(joints) > 1:
                lengths.append(np.linalg.norm(joint - self.frame_placement(joints[-2]).position))
            cached = self._reach[finger] = (self._model.getFrameId(joints[-1]),
                                            float(max(lengths)) + CONTACT_REACH_MARGIN_M)
        frame_id, reach = cached
        p = np.asarray(point_base, dtype=float)  # (the planner's: checked on arrival)
        v = (p if self._base_identity else self._p_w_b + self._R_w_b @ p) - (
            self._data.oMf[frame_id].translation)
        return math.sqrt(float(v @ v)), reach

    # --- Jacobians ----------------------------------------------------------------------

    def _contact_lever(self, f: _Finger, point_base: FloatArray) -> FloatArray:
        """Return R_w_tip r_tip: from the tip frame's origin to the point, world axes."""
        p = _vector3('contact point', point_base)
        p_w = p if self._base_identity else self._p_w_b + self._R_w_b @ p
        return p_w - self._data.oMf[f.tip_frame_id].translation

    def contact_jacobian(self, finger: str, point_base: FloatArray | None = None) -> FloatArray:
        """
        Return J, the translational Jacobian of the contact point, in the base frame.

        The contact point is a point fixed on the finger's tip link that lies at
        ``point_base`` at the current configuration: ``J = R_b_w (J_lin - [R r]x J_ang)``
        with J_lin, J_ang the tip frame's Jacobian (LOCAL_WORLD_ALIGNED) and R r the lever
        from the tip frame's origin to the point (world axes).

        :param finger: finger name.
        :param point_base: the contact point, base frame, shape (3,), m; default the finger's
            contact_offset on its tip link.
        :return: J, shape (3, n), columns in the finger's joint order, m/rad; read-only and
            shared with every caller asking for the same finger and point until the next
            :meth:`update`.
        """
        f = self._finger(finger)
        key = (finger, None if point_base is None else np.asarray(point_base, float).tobytes())
        J = self._jacobians.get(key)
        if J is not None:  # the planner and the damping ask for the same J at each update
            return J
        if point_base is None:
            point_base = self.point_in_base(f.config.tip_link, f.config.contact_offset)
        lever_w = self._contact_lever(f, point_base)
        J6 = pin.getFrameJacobian(self._model, self._data, f.tip_frame_id,
                                  pin.LOCAL_WORLD_ALIGNED)[:, f.idx_v]
        J_w = J6[:3] - _skew(lever_w) @ J6[3:]
        J = J_w if self._base_identity else self._R_w_b.T @ J_w
        J.flags.writeable = False  # shared by every caller until the next update
        if len(self._jacobians) > 64:
            self._jacobians.clear()
        self._jacobians[key] = J
        return J

    def angular_jacobian(self, finger: str) -> FloatArray:
        """
        Return the angular Jacobian of a finger's tip link, in the base frame.

        ``omega_base = J_ang qdot``: the same for every point of the link (a torsion spring
        about a contact normal n turns the joints by ``n^T J_ang``).

        :param finger: finger name.
        :return: J_ang, shape (3, n), columns in the finger's joint order, 1 (rad/s per rad/s).
        """
        f = self._finger(finger)
        J6 = pin.getFrameJacobian(self._model, self._data, f.tip_frame_id,
                                  pin.LOCAL_WORLD_ALIGNED)[:, f.idx_v]
        J_ang = np.array(J6[3:])
        return J_ang if self._base_identity else self._R_w_b.T @ J_ang

    def contact_jacobian_derivative(self, finger: str, point_base: FloatArray | None = None
                                    ) -> FloatArray:
        """
        Return H, the derivative of :meth:`contact_jacobian` with respect to the joints.

        Uses Pinocchio's kinematic Hessian. Its (6, nv, nv) array reaches Python laid out
        column-major while claiming the default layout, so it is re-read with
        ``H.ravel().reshape(H.shape, order='F')``, which gives ``H[a, j, i] = dJ[a, j]/dq_i``.
        For the point at lever R r (world axes) from the tip frame's origin,
        ``dJ_p/dq_i = dJ_lin/dq_i - [omega_i x R r]x J_ang - [R r]x dJ_ang/dq_i`` with omega_i
        the i-th column of J_ang (the point is fixed on the link, so d(R r)/dq_i = omega_i x R r).

        :param finger: finger name.
        :param point_base: the contact point, base frame, shape (3,), m (default as in
            :meth:`contact_jacobian`).
        :return: H, shape (3, n, n), base frame, ``H[a, j, i] = dJ[a, j] / dtheta_i``, m/rad^2.
        """
        f = self._finger(finger)
        if point_base is None:
            point_base = self.point_in_base(f.config.tip_link, f.config.contact_offset)
        if not self._hessians_ready:
            pin.computeJointKinematicHessians(self._model, self._data, self._q)
            self._hessians_ready = True
        H_raw = pin.getFrameKinematicHessian(self._model, self._data, f.tip_frame_id,
                                             pin.LOCAL_WORLD_ALIGNED)
        H6 = H_raw.ravel().reshape(H_raw.shape, order='F')
        idx = f.idx_v
        H6 = H6[:, idx][:, :, idx]
        J6 = pin.getFrameJacobian(self._model, self._data, f.tip_frame_id,
                                  pin.LOCAL_WORLD_ALIGNED)[:, idx]
        r = self._contact_lever(f, point_base)
        J_ang = J6[3:]
        n = len(idx)
        H = np.empty((3, n, n))
        S_r = _skew(r)
        for i in range(n):
            dr = np.cross(J_ang[:, i], r)
            H[:, :, i] = H6[:3, :, i] - _skew(dr) @ J_ang - S_r @ H6[3:, :, i]
        return H if self._base_identity else np.einsum('ab,ajk->bjk', self._R_w_b, H)

    def joint_inertia(self, finger: str) -> FloatArray:
        """
        Return a finger's joint-space inertia at the last :meth:`update`'s configuration.

        Runs Pinocchio's CRBA (``pin.crba``) for the whole hand, once per configuration, and
        returns the finger's block ``M[idx, idx]`` (rows and columns in the finger's joint
        order): the inertia the finger's joints feel with the other joints held, which is what
        a per-finger controller sees. M is symmetrised from its upper triangle (the part CRBA
        is specified to fill). The URDF's link inertias only: motor and gearbox (armature)
        inertia is not included unless the URDF declares it.

        :param finger: finger name.
        :return: M, shape (n, n), kg*m^2 (kg for a prismatic joint), symmetric positive
            definite when every link of the finger has mass.
        """
        f = self._finger(finger)
        M = self._inertia
        if M is None:  # one CRBA per configuration, shared by the fingers
            upper = np.triu(np.asarray(pin.crba(self._model, self._data, self._q)))
            M = self._inertia = upper + np.triu(upper, 1).T
        return M[f.block]  # a copy (advanced indexing)


def _vector3(what: str, value) -> FloatArray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,):
        v = v.reshape(-1)
        if v.size != 3:
            raise ShapeError(what, '(3,)', f'({v.size},)')
    if not math.isfinite(v[0] + v[1] + v[2]):
        raise InputError(what, 'has a non-finite value')
    return v


def _skew(v: FloatArray) -> FloatArray:
    """Return [v]x for a float array of shape (3,) (spatial.skew without its conversions)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def load_hand(source: str | Path | HandConfig | Mapping[str, object], *,
              robot_description: str | None = None) -> HandModel:
    """
    Load a hand from a YAML file, a configuration, or flat parameters.

    :param source: a ``ros__parameters`` YAML path, a :class:`HandConfig`, or a parameter
        mapping (``'hand.base_frame'`` style names, as rclpy gives them).
    :param robot_description: URDF XML to use instead of the configured source (the node's
        ``robot_description``).
    :return: the hand model, checked against the configuration.
    :raises KinematicsModelError: for a bad configuration or URDF.
    """
    if isinstance(source, HandConfig):
        config = source
    elif isinstance(source, Mapping):
        config = hand_config_from_parameters(source)
    else:
        config = load_hand_config(source)
    return HandModel.from_config(config, robot_description=robot_description)


__all__ = ['EXAMPLE_ROBOT_DATA_PREFIX', 'FingerConfig', 'flatten_parameters', 'HandConfig',
           'hand_config_from_parameters', 'HandModel', 'load_hand', 'load_hand_config',
           'NODE_NAME', 'resolve_urdf_path']
