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
The node's parameter schema (``parameters.yaml``): specs, validation, descriptor fields.

No rclpy here: ``planner_node`` turns :func:`descriptor_fields` into a ParameterDescriptor,
calls :func:`validate_value` from its on-set callback and :func:`core_config` from its
post-set callback.

The schema uses generate_parameter_library's leaf format (``type``, ``description``,
``default_value``, ``read_only``, ``validation``) and its ``__map_<param>`` groups, expanded once
per finger of ``hand.fingers``: ``__map_hand.fingers: {joints: ...}`` under ``hand`` gives
``hand.index.joints``, ``hand.thumb.joints``, ... Supported validators: ``gt<>``, ``gt_eq<>``,
``lt<>``, ``lt_eq<>``, ``bounds<>``, ``one_of<>``, ``fixed_size<>``, ``size_gt<>``,
``not_empty<>``, ``unique<>``, ``element_bounds<>``, ``lower_element_bounds<>``,
``subset_of<>``, and three of this package: ``unit_quaternion<>``, ``stiffness_layout<>``
(21 or 36 values, a symmetric 6x6; ``["empty"]`` also allows none) and ``same_size_as<>``
(as many values as the finger's parameter named, e.g. ``joints``; ``"empty"`` also allows
none, ``"one"`` also allows a single value for every joint), ``fixed_size_or_empty<>``
(exactly n values or none), ``nonzero_norm<>`` (a vector of nonzero length) and
``name_tokens<>`` (strings that are ROS name tokens: a finger name is in its topics). On an
array, ``gt<>``, ``gt_eq<>``, ``lt<>`` and ``lt_eq<>`` hold for every element (the strict
lower bound that ``lower_element_bounds<>`` cannot say).
"""

from dataclasses import dataclass
import math
from pathlib import Path
import re
from typing import Any, Callable, Iterable, Mapping, Sequence

from compliance_planner.errors import InputError, named_with_closest
from compliance_planner.node_logic import CoreConfig, STALE_ACTIONS, WATCHABLE_INPUTS
from compliance_planner.spatial import (
    check_symmetric, elements_to_symmetric, Pose, QUATERNION_ACCEPT_TOLERANCE,
    quaternion_to_rotation,
)
from compliance_planner.yaml_file import node_parameters, read_yaml, YamlFileError
import numpy as np
import yaml

#: Name of the node (top key of the schema and of the parameter files).
NODE_NAME = 'compliance_planner'
SCHEMA_PATH = Path(__file__).with_name('parameters.yaml')
TYPES = ('bool', 'int', 'double', 'string', 'bool_array', 'int_array', 'double_array',
         'string_array')
_MAP_PREFIX = '__map_'
_NO_DEFAULT = object()

#: Longest timer period the node creates, s (about 31.7 years): the schema's rates only need
#: to be > 0, and rclpy's ``create_timer`` overflows int64 nanoseconds beyond about 9.2e9 s
#: (a rate below about 1.1e-10 Hz). This bound is well inside that, and keeps the replay's
#: timer model in range: every bag stamped after 2001 starts after the first multiple of
#: 1e18 ns, and the closing tick (2e18 ns) fits the /clock message's int32 seconds.
MAX_TIMER_PERIOD_S = 1.0e9


def timer_period_s(rate_hz: float) -> float:
    """
    Return the period (s) of a timer at ``rate_hz``, at most :data:`MAX_TIMER_PERIOD_S`.

    A rate so low that its timer would fire after decades (1e-300 Hz, say, whose period does
    not fit int64 ns) gets the longest period instead of an overflow in ``create_timer``.

    :raises ValueError: for a rate that is not > 0 (0, negative or NaN).
    """
    rate = float(rate_hz)
    if not rate > 0.0:
        raise ValueError(f'a timer rate must be > 0 Hz, got {rate_hz!r}')
    return min(1.0 / rate, MAX_TIMER_PERIOD_S)


@dataclass(frozen=True)
class ParameterSpec:
    """
    One parameter of the schema.

    :ivar name: dotted name, e.g. ``limits.index.joint_stiffness_max``.
    :ivar param_type: one of :data:`TYPES` (the schema's ``type``).
    :ivar description: with units and frame.
    :ivar default: the default value, or :data:`REQUIRED`.
    :ivar read_only: structural parameter (set once at start).
    :ivar validation: validator name -> arguments (gpl format).
    :ivar finger: the finger of a mapped parameter, else None.
    """

    name: str
    param_type: str
    description: str
    default: Any
    read_only: bool
    validation: Mapping[str, Any]
    finger: str | None = None

    @property
    def required(self) -> bool:
        """Return True when the parameter has no default."""
        return self.default is _NO_DEFAULT


REQUIRED = _NO_DEFAULT


def load_schema(path: str | Path | None = None) -> dict:
    """
    Read the schema tree (the mapping under ``compliance_planner``).

    :param path: schema file (default the packaged ``parameters.yaml``).
    """
    data = yaml.safe_load(Path(path or SCHEMA_PATH).read_text())
    return data[NODE_NAME]


def _is_leaf(node: Mapping) -> bool:
    return isinstance(node, Mapping) and 'type' in node and not isinstance(node['type'], Mapping)


def _walk(tree: Mapping, prefix: str, fingers: Sequence[str], finger: str | None,
          out: dict[str, ParameterSpec]) -> None:
    for key, node in tree.items():
        if key.startswith(_MAP_PREFIX):
            for f in fingers:
                _walk(node, f'{prefix}{f}.', fingers, f, out)
            continue
        name = prefix + key
        if _is_leaf(node):
            if node['type'] not in TYPES:
                raise InputError(name, f'unknown type {node["type"]!r} in the schema')
            out[name] = ParameterSpec(
                name=name, param_type=node['type'], description=str(node.get('description', '')),
                default=node.get('default_value', _NO_DEFAULT),
                read_only=bool(node.get('read_only', False)),
                validation=dict(node.get('validation') or {}), finger=finger)
        else:
            _walk(node, name + '.', fingers, finger, out)


def parameter_specs(fingers: Sequence[str] = (), schema: Mapping | None = None
                    ) -> dict[str, ParameterSpec]:
    """
    Return every parameter of the schema, mapped groups expanded for the given fingers.

    :param fingers: the values of ``hand.fingers`` (none: only the unmapped parameters).
    :param schema: a schema tree (default :func:`load_schema`).
    :return: name -> spec, in schema order.
    """
    if isinstance(fingers, (str, bytes)) or not isinstance(fingers, Sequence) or not all(
            isinstance(f, str) for f in fingers):
        raise InputError('hand.fingers', f'expected a list of finger names, got {fingers!r}')
    out: dict[str, ParameterSpec] = {}
    _walk(load_schema() if schema is None else schema, '', tuple(fingers), None, out)
    return out


#: A ROS name token: what a finger name must be (``fingers/<finger>/stiffness``).
_NAME_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


def _finite(v: Any) -> bool:
    """Return whether a number is finite as a double (an int too large for one is not)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:g}'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    return repr(value)


def check_type(spec: ParameterSpec, value: Any) -> str | None:
    """
    Return why value does not have the spec's type, or None.

    Integers are not accepted for doubles (as rclpy does; write ``50.0``).

    :param spec: the parameter.
    :param value: the value.
    """
    t = spec.param_type
    scalar = {'bool': (bool,), 'int': (int,), 'double': (float,), 'string': (str,)}
    base = t.replace('_array', '')
    ok_types = scalar[base]

    def ok(v):
        return isinstance(v, ok_types) and (base == 'bool' or not isinstance(v, bool))

    def integer(v):
        return base == 'double' and isinstance(v, int) and not isinstance(v, bool)

    if t.endswith('_array'):
        if not isinstance(value, (list, tuple)) or not all(ok(v) for v in value):
            hint = ''
            if isinstance(value, (list, tuple)):
                k = next(i for i, v in enumerate(value) if not ok(v))
                hint = (f' (element {k} is an integer: write {value[k]}.0)' if integer(value[k])
                        else f' (element {k} is {value[k]!r})')
            return (f'parameter {spec.name!r}: expected a list of {base} values, got '
                    f'{_fmt(value)}{hint}')
    elif not ok(value):
        hint = f' (an integer: write {value}.0)' if integer(value) else ''
        return f'parameter {spec.name!r}: expected a {t}, got {_fmt(value)}{hint}'
    return None


#: rule -> (its arguments -> (the test of one value, the rule in words)).
_COMPARISONS: dict[str, Callable[..., tuple[Callable[[Any], bool], str]]] = {
    'gt<>': lambda a: (lambda v: v > a, f'must be > {_fmt(a)}'),
    'gt_eq<>': lambda a: (lambda v: v >= a, f'must be >= {_fmt(a)}'),
    'lt<>': lambda a: (lambda v: v < a, f'must be < {_fmt(a)}'),
    'lt_eq<>': lambda a: (lambda v: v <= a, f'must be <= {_fmt(a)}'),
    'bounds<>': lambda lo, hi: (lambda v: lo <= v <= hi,
                                f'must be within [{_fmt(lo)}, {_fmt(hi)}]'),
    'element_bounds<>': lambda lo, hi: (lambda v: lo <= v <= hi,
                                        f'must be within [{_fmt(lo)}, {_fmt(hi)}]'),
    'lower_element_bounds<>': lambda a: (lambda v: v >= a, f'every element must be >= {_fmt(a)}'),
}


def _reject(spec: ParameterSpec, rule: str, value: Any) -> str:
    return f'parameter {spec.name!r}: {rule}; got {_fmt(value)}'


def validate_value(spec: ParameterSpec, value: Any,
                   lookup: Callable[[str], Any] | None = None) -> str | None:
    """
    Return why value is not valid for the parameter, or None if it is.

    The reason names the parameter, the bounds and the value, e.g.
    ``parameter 'planner.spring_max': must be within [0, 1e+06]; got -1``.

    :param spec: the parameter.
    :param value: the candidate value.
    :param lookup: name -> current value of another parameter (for ``same_size_as<>``).
    """
    reason = check_type(spec, value)
    if reason:
        return reason
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    numeric = spec.param_type in ('int', 'double', 'int_array', 'double_array')
    if numeric and not all(_finite(v) for v in values):
        return _reject(spec, 'must be finite (and fit a double)', value)
    for rule, args in spec.validation.items():
        args = [] if args is None else list(args) if isinstance(args, (list, tuple)) else [args]
        comparison = _COMPARISONS.get(rule)
        if comparison is not None:
            good, text = comparison(*args)
            if not all(good(v) for v in values):
                if isinstance(value, (list, tuple)):  # the first element that breaks it
                    k = next(i for i, v in enumerate(values) if not good(v))
                    text += f' (element {k} is {_fmt(values[k])})'
                return _reject(spec, text, value)
        if rule == 'one_of<>' and value not in args[0]:
            return _reject(spec, f'must be one of {_fmt(list(args[0]))}', value)
        if rule == 'subset_of<>' and not all(v in args[0] for v in values):
            return _reject(spec, f'every element must be one of {_fmt(list(args[0]))}', value)
        if rule == 'fixed_size<>' and len(values) != args[0]:
            return _reject(spec, f'must have exactly {args[0]} values', value)
        if rule == 'size_gt<>' and not len(values) > args[0]:
            return _reject(spec, f'must have more than {args[0]} values', value)
        if rule == 'not_empty<>' and (len(value) == 0):
            return _reject(spec, 'must not be empty', value)
        if rule == 'unique<>' and len(set(values)) != len(values):
            return _reject(spec, 'must not repeat a value', value)
        if rule == 'fixed_size_or_empty<>' and len(values) not in (0, args[0]):
            return _reject(spec, f'must have exactly {args[0]} values (or none)', value)
        if rule == 'name_tokens<>':
            bad = [v for v in values if not _NAME_TOKEN.fullmatch(v)]
            if bad:
                return _reject(spec, 'every element must be a ROS name token (letters, digits '
                               f'and _, not first a digit: it names topics); not {bad[0]!r}',
                               value)
        if rule == 'nonzero_norm<>' and not math.hypot(*values) > 1e-12:
            return _reject(spec, 'must be a nonzero vector', value)
        if rule == 'unit_quaternion<>':
            norm = math.sqrt(sum(v * v for v in values))
            # as a grasp file's and the compliance_frame topic's: four decimals are taken
            # (core_config renormalizes)
            if abs(norm - 1.0) > QUATERNION_ACCEPT_TOLERANCE:
                return _reject(spec, f'must be a unit quaternion (x, y, z, w); norm {norm:.6g}',
                               value)
        if rule == 'stiffness_layout<>':
            allowed = (21, 36) + ((0,) if 'empty' in args else ())
            if len(values) not in allowed:
                return _reject(spec, 'must have ' + ' or '.join(str(a) for a in allowed)
                               + ' values (6x6 row-major, or its upper triangle)', value)
            if len(values) == 36:
                # the topic's test (desired_stiffness_weights): relative to the largest entry
                try:
                    check_symmetric(spec.name, np.asarray(values, dtype=float).reshape(6, 6))
                except InputError as exc:
                    return _reject(spec, f'must be a symmetric 6x6 ({exc.problem})', value)
        if rule == 'same_size_as<>' and lookup is not None and spec.finger is not None:
            other = f'hand.{spec.finger}.{args[0]}'
            sized = lookup(other)
            if sized is None:  # not set: its own check says so
                continue
            n = len(sized) if isinstance(sized, (list, tuple)) else 0  # (its own check rejects)
            allowed_sizes = ({n} | ({0} if 'empty' in args[1:] else set())
                             | ({1} if 'one' in args[1:] else set()))
            if len(values) not in allowed_sizes:
                extra = ' (or none)' if 'empty' in args[1:] else ''
                extra += ' (or 1 for all)' if 'one' in args[1:] else ''
                return _reject(spec, f'must have {n} values{extra}, one per joint of {other}',
                               value)
    return None


def validate_parameters(values: Mapping[str, Any], specs: Mapping[str, ParameterSpec]
                        ) -> list[str]:
    """
    Validate a whole parameter set (defaults filled in); return every reason found.

    :param values: name -> value.
    :param specs: from :func:`parameter_specs`.
    """
    reasons = []
    for name, spec in specs.items():
        if name not in values or values[name] is None:
            if spec.required:
                reasons.append(f'parameter {name!r} is required: {spec.description}')
            continue
        reason = validate_value(spec, values[name], values.get)
        if reason:
            reasons.append(reason)
    if not reasons:
        reasons += cross_check(values)
    return reasons


def cross_check(values: Mapping[str, Any]) -> list[str]:
    """
    Return why valid parameter values do not go together (rules between parameters).

    ``planner.spring_min <= planner.spring_max`` and ``<= limits.fingertip_stiffness_max``:
    checked at start, by the offline tools and by the node's on-set callback alike.

    :param values: name -> value, each valid on its own (defaults filled in).
    """
    lo, hi = values.get('planner.spring_min'), values.get('planner.spring_max')
    if isinstance(lo, float) and isinstance(hi, float) and lo > hi:
        return [f"parameter 'planner.spring_min' must be <= planner.spring_max ({hi:g}); "
                f'got {lo:g}']
    cap = values.get('limits.fingertip_stiffness_max')
    if isinstance(lo, float) and isinstance(cap, float) and lo > cap:
        return [f"parameter 'planner.spring_min' must be <= limits.fingertip_stiffness_max "
                f'({cap:g}), the cap on every spring; got {lo:g}']
    return []


#: Parameters that rclpy declares on every node (they are no typo in a parameter file).
RCLPY_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})


def unknown_parameters(names: Iterable[str], specs: Mapping[str, ParameterSpec]) -> list[str]:
    """
    Return the names that are no parameter of the node, each with the closest known name.

    rclpy ignores a parameter file's values for parameters the node does not declare, so a
    misspelt name silently leaves the default in place: the node warns about these at start
    and the offline tools on stderr. rclpy's own parameters (:data:`RCLPY_PARAMETERS`,
    ``qos_overrides.*``) are known.

    :param names: the names a parameter file (or ``-p``) sets.
    :param specs: the node's parameters (:func:`parameter_specs` of its fingers).
    :return: e.g. ``["'gains.null_space_stifness' (did you mean 'gains.null_space_stiffness'?)"]``,
        sorted by name.
    """
    out = []
    for name in sorted(set(names)):
        if name in specs or name in RCLPY_PARAMETERS or name.startswith('qos_overrides.'):
            continue
        members = sorted(s for s in specs if s.startswith(name + '.'))
        if members:  # `limits.thumb:` with nothing under it: a group, not a typo
            out.append(f'{name!r} (a group with no parameters under it: give them, e.g. '
                       f'{members[0]!r})')
            continue
        out.append(named_with_closest(name, specs))
    return out


def unknown_parameters_warning(names: Iterable[str], specs: Mapping[str, ParameterSpec]
                               ) -> str | None:
    """Return the warning for :func:`unknown_parameters` of names, or None when all are known."""
    unknown = unknown_parameters(names, specs)
    if not unknown:
        return None
    return ('unknown parameters, ignored (their defaults are used): ' + ', '.join(unknown))


def parameter_file_warning(path: str | Path | Sequence[str | Path], *,
                           node_name: str = NODE_NAME, full_name: str | None = None
                           ) -> str | None:
    """
    Return :func:`unknown_parameters_warning` of a parameter file (or files), or None.

    None as well when the file cannot be read or names no valid finger list: the tool that
    reads it then says why.

    :param path: the ``ros__parameters`` YAML file, or files layered in order.
    :param node_name: the node key.
    :param full_name: the full name of the node whose keys are read (a recording's node), as
        for :func:`read_parameter_files`: the keys the values are read from.
    """
    try:
        values = read_parameter_files(path, node_name=node_name, full_name=full_name)
        specs = parameter_specs(values.get('hand.fingers') or ())
    except InputError:
        return None
    return unknown_parameters_warning(values, specs)


def with_defaults(values: Mapping[str, Any], specs: Mapping[str, ParameterSpec]
                  ) -> dict[str, Any]:
    """
    Return values with the schema default of every parameter not given (or None).

    :param values: name -> value (None = not set).
    :param specs: the specs.
    """
    out = {k: v for k, v in values.items() if v is not None}
    for name, spec in specs.items():
        if name not in out and not spec.required:
            out[name] = spec.default
    return out


def descriptor_fields(spec: ParameterSpec) -> dict[str, Any]:
    """
    Return the fields of an rcl_interfaces/ParameterDescriptor for a spec.

    Scalar bounds become ``floating_point_range`` / ``integer_range`` (inclusive; a strict
    ``gt<>`` is also checked in the on-set callback); every validator is also written out in
    ``additional_constraints``.

    :param spec: the parameter.
    :return: ``{'description', 'read_only', 'additional_constraints', 'range'}`` with
        range ``(from, to)`` or None.
    """
    lo, hi = -math.inf, math.inf
    v = spec.validation
    if spec.param_type in ('int', 'double'):
        for rule in ('gt<>', 'gt_eq<>'):
            if rule in v:
                lo = max(lo, v[rule][0])
        for rule in ('lt<>', 'lt_eq<>'):
            if rule in v:
                hi = min(hi, v[rule][0])
        if 'bounds<>' in v:
            lo, hi = max(lo, v['bounds<>'][0]), min(hi, v['bounds<>'][1])
    rng = None
    if math.isfinite(lo) or math.isfinite(hi):
        big = 2 ** 31 - 1 if spec.param_type == 'int' else 1.7976931348623157e308
        rng = (lo if math.isfinite(lo) else -big, hi if math.isfinite(hi) else big)
    constraints = ', '.join(f'{k}{"" if a is None else " " + _fmt(a)}' for k, a in v.items())
    return {'description': spec.description, 'read_only': spec.read_only,
            'additional_constraints': constraints, 'range': rng}


def read_parameter_file(path: str | Path, *, node_name: str = NODE_NAME) -> dict[str, Any]:
    """
    Read a ``ros__parameters`` file into flat dotted names.

    The node's keys are ``/**``, ``/**/<node>``, ``<node>`` and ``/<node>``, merged as rcl
    merges them (:func:`~compliance_planner.yaml_file.node_parameters`: in the order they
    appear); without ``<node>`` and ``/<node>``, the one key of a namespaced node,
    ``/<namespace>/<node>``, too, as a node started in that namespace reads it.

    :param path: the YAML file.
    :param node_name: the node key.
    :return: name -> value.
    :raises InputError: when the file cannot be read, is not YAML, has no key for the node
        (naming the keys it has) or has one without a ``ros__parameters`` mapping.
    """
    try:
        return node_parameters(read_yaml(path, what='the parameter file') or {}, node_name)
    except YamlFileError as exc:
        raise InputError(str(path), exc.reason) from None


def parameter_files(params: str | Path | Sequence[str | Path]) -> tuple[Path, ...]:
    """Return the parameter files of one path or a sequence of them, in order."""
    if isinstance(params, (str, Path)):
        return (Path(params),)
    return tuple(Path(p) for p in params)


def read_parameter_files(params: str | Path | Sequence[str | Path], *,
                         node_name: str = NODE_NAME, full_name: str | None = None
                         ) -> dict[str, Any]:
    """
    Read one or several ``ros__parameters`` files, as the node reads several --params-file.

    rcl's rule: one entry per node key (``/**``, ``compliance_planner``, ...), in the order
    the keys first appear across the files, a later file's values replacing an entry's (an
    array whole); then the entries in that order. A preset of ``config/presets/`` after the
    hand file, both under ``compliance_planner:``, overrides it.

    With ``full_name``, the full name of the node whose parameters they are (a node's own
    recording names it: ``/right_hand/compliance_planner``), each file's keys that rcl gives
    that node (``/**``, ``/**/compliance_planner``, ``/right_hand/compliance_planner``, never
    another namespace's); a file with none of them is read for ``node_name`` at the root
    instead (``compliance_planner:``, the bundled files' key: :func:`parameter_key_notes`
    says so).

    :param params: a file, or files in order.
    :param node_name: the node key.
    :param full_name: the node's full name, when known.
    :raises InputError: as :func:`read_parameter_file`.
    """
    from compliance_planner.yaml_file import merge_entries, namespaced_key, node_entries, root_key
    entries = []
    namespaced, root = [], []  # (files with /** only are for both)
    for path in parameter_files(params):
        try:
            found = node_entries(read_yaml(path, what='the parameter file') or {}, node_name,
                                 full_name=full_name)
        except YamlFileError as exc:
            raise InputError(str(path), exc.reason) from None
        entries += found
        if full_name is not None or '/' in node_name.strip('/'):
            continue  # the keys rcl gives one node: none of another namespace's
        spaced = [k for k, _ in found if namespaced_key(k, node_name)]
        if spaced:
            namespaced.append((path, spaced[0]))
        if any(root_key(k, node_name) for k, _ in found):
            root.append(path)
    if namespaced and root:
        path, key = namespaced[0]
        raise InputError(str(path), f'has only {key!r}, the key of a namespaced node, and '
                                    f'{root[0]} is for the node at the root: a node reads one '
                                    'or the other, not both')
    if len({k for _, k in namespaced}) > 1:
        raise InputError(str(namespaced[1][0]), f'{namespaced[1][1]!r} is another namespace '
                                                f'than {namespaced[0][1]!r}')
    return merge_entries(entries)


def parameter_key_notes(params: str | Path | Sequence[str | Path], *, node_name: str = NODE_NAME,
                        full_name: str | None = None) -> list[str]:
    """
    Return a sentence for each file read for other keys than those of ``full_name``.

    :func:`read_parameter_files` reads a file without any key of the node ``full_name`` for
    ``node_name`` at the root; this says which keys it read then. Files that cannot be read
    are left to it.
    """
    from compliance_planner.yaml_file import read_keys
    if full_name is None:
        return []
    notes = []
    for path in parameter_files(params):
        try:
            keys, instead = read_keys(read_yaml(path, what='the parameter file') or {},
                                      node_name, full_name=full_name)
        except YamlFileError:
            continue
        if instead:
            notes.append(f'{path} has none of the keys the node {full_name} reads (/**, '
                         f'/**/{full_name.rsplit("/", 1)[-1]}, {full_name} or a wildcard '
                         f'matching it): read {", ".join(map(repr, keys))} instead')
    return notes


def weights_matrix(values: Sequence[float]) -> np.ndarray | None:
    """
    Return the 6x6 weights of ``planner.weights`` (None when empty: all 1).

    :param values: 0, 21 or 36 values.
    """
    v = np.asarray(list(values), dtype=float)
    if v.size == 0:
        return None
    return v.reshape(6, 6) if v.size == 36 else elements_to_symmetric(v, 6)


def core_config(values: Mapping[str, Any]) -> CoreConfig:
    """
    Build the core's configuration from validated parameters (defaults filled in).

    :param values: name -> value.
    :return: the configuration.
    """
    fingers = tuple(values['hand.fingers'])
    q = np.asarray(values['planner.compliance_frame.orientation'], dtype=float)
    position = list(values['planner.compliance_frame.position'] or [])
    # empty position: no default centre given, the core uses the active contacts' centroid
    center = (Pose(np.asarray(position, dtype=float),
                   quaternion_to_rotation(q / np.linalg.norm(q))) if position else None)
    watched = tuple(values['timeouts.watched_inputs'])
    assert set(watched) <= set(WATCHABLE_INPUTS)
    assert values['timeouts.on_stale'] in STALE_ACTIONS
    spring_max = min(float(values['planner.spring_max']),
                     float(values['limits.fingertip_stiffness_max']))
    return CoreConfig(
        fingers=fingers,
        joints={f: tuple(values[f'hand.{f}.joints']) for f in fingers},
        base_frame=str(values['hand.base_frame']),
        default_center=center,
        contact_model=str(values['planner.contact_model']),
        spring_min=float(values['planner.spring_min']),
        spring_max=spring_max,
        default_weights=weights_matrix(values['planner.weights']),
        free_space_stiffness=float(values['planner.free_space_stiffness']),
        free_space_joint_stiffness=float(values['gains.free_space_joint_stiffness']),
        input_timeout=float(values['timeouts.input']),
        watched_inputs=watched,
        on_stale=str(values['timeouts.on_stale']),
        max_stiffness_rate=float(values['planner.max_stiffness_rate']),
        max_joint_stiffness_rate=float(values['planner.max_joint_stiffness_rate']),
        # two periods of the timer that steps: the clock's roundoff (1.75e9 s holds
        # 2.4e-7 s) and a late timer are not cut, a jump of the clock is
        max_step_dt=2.0 * timer_period_s(values['publish.rate']
                                         if values['publish.mode'] == 'timer'
                                         else values['publish.watchdog_rate']),
        **contact_settings(values))


def contact_settings(values: Mapping[str, Any]) -> dict[str, Any]:
    """
    Return the CoreConfig fields of the ``contacts.*`` parameters (contacts from kinematics).

    :param values: name -> value (defaults filled in; missing ones take the schema default).
    :return: ``contact_frame``, ``contact_source``, ``refresh_rate``, ``tip_links``,
        ``in_contact`` and ``tip_contacts`` (finger -> (point, unit inward normal), tip-link
        frame).
    """
    fingers = tuple(values['hand.fingers'])
    tip_contacts, in_contact, tip_links = {}, {}, {}
    for f in fingers:
        offset = np.asarray(values.get(f'contacts.{f}.link_offset', [0.0, 0.0, 0.0]),
                            dtype=float)
        normal = np.asarray(values.get(f'contacts.{f}.normal', [0.0, 0.0, 1.0]), dtype=float)
        peak = float(np.max(np.abs(normal)))  # its direction, however long (1e200 squared
        unit = normal / peak                   # overflows: the norm would be inf)
        tip_contacts[f] = (offset, unit / np.linalg.norm(unit))
        in_contact[f] = bool(values.get(f'contacts.{f}.in_contact', True))
        tip_links[f] = str(values.get(f'hand.{f}.tip_link', ''))
    return {'contact_frame': str(values.get('contacts.frame', 'base')),
            'contact_source': str(values.get('contacts.source', 'topic')),
            'refresh_rate': float(values.get('contacts.refresh_rate', 50.0)),
            'tip_links': tip_links, 'in_contact': in_contact, 'tip_contacts': tip_contacts}


def build_core(values: Mapping[str, Any], *, robot_description: str | None = None):
    """
    Build a :class:`~compliance_planner.node_logic.PlannerCore` from node parameters.

    Loads the hand (Pinocchio, through ``finger_kinematics``), the gain model and the core:
    what the node does at start, and what the MCAP replay tool does without DDS.

    :param values: name -> value, e.g. :func:`read_parameter_file` of the config.
    :param robot_description: URDF XML overriding ``hand.urdf_path``.
    :return: (core, hand model, gain model).
    :raises InputError: listing every invalid parameter.
    :raises KinematicsModelError: for a bad hand configuration or URDF.
    """
    from compliance_planner.finger_kinematics import load_hand
    from compliance_planner.node_logic import gain_limits, HandGains, PlannerCore
    fingers = values.get('hand.fingers') or []
    specs = parameter_specs(fingers)
    full = with_defaults(values, specs)
    reasons = validate_parameters(full, specs)
    if reasons:
        raise InputError('parameters', '; '.join(reasons))
    hand_values = {k: v for k, v in full.items() if k.split('.')[0] in ('hand', 'limits', 'gains')}
    if not hand_values.get('limits.' + fingers[0] + '.joint_torque_max', [1]):
        for f in fingers:
            if not hand_values.get(f'limits.{f}.joint_torque_max'):
                hand_values.pop(f'limits.{f}.joint_torque_max', None)
    hand = load_hand(hand_values, robot_description=robot_description)
    gains = HandGains(gain_limits(full, hand.joint_torque_max))
    return PlannerCore(core_config(full), hand, gains), hand, gains
