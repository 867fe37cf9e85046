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

"""Reading the YAML files the tools take (grasps, hands, joint positions, parameters), once."""

from pathlib import Path
from typing import Any, Iterable

import yaml


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a mapping that repeats a key (it keeps the last one)."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:
        if key_node.tag == 'tag:yaml.org,2002:merge':  # << merges may be overridden
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            first = seen.setdefault(key, key_node)
        except TypeError:  # an unhashable key: the constructor below says so
            continue
        if first is not key_node:
            raise yaml.constructor.ConstructorError(
                None, None, f'duplicate key {key!r} (first on line {first.start_mark.line + 1}; '
                            'a repeated key would silently replace the first)',
                key_node.start_mark)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                                 _unique_mapping)


class YamlFileError(Exception):
    """A file that is not readable YAML; ``reason`` says why (the caller names the file)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def read_yaml(path: str | Path, *, what: str = '') -> Any:
    """
    Return the YAML document of a file.

    :param path: the file.
    :param what: what the file is, in the 'cannot read' reason (e.g. 'the parameter file').
    :raises YamlFileError: when it cannot be read, is not UTF-8 text, is not valid YAML,
        repeats a key in a mapping or is nested too deeply for the parser.
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        target = f' {what}' if what else ''
        raise YamlFileError(f'cannot read{target}: {exc.strerror or exc}') from None
    except UnicodeDecodeError as exc:
        raise YamlFileError(f'not UTF-8 text ({exc.reason} at byte {exc.start})') from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a safe loader
    except yaml.YAMLError as exc:
        raise YamlFileError(f'not valid YAML: {exc}') from None
    except RecursionError:
        raise YamlFileError('not valid YAML: nested too deeply') from None


def key_matches(key: Any, full_name: str) -> bool:
    """
    Return whether a top-level key of a parameter file is for the node named ``full_name``.

    rcl's rule, checked against rclpy: a key without the leading ``/`` is read with it; ``*``
    stands for one name token, ``**`` for any number of them (none too). The node
    ``/right_hand/compliance_planner`` reads ``/**``, ``/**/compliance_planner``,
    ``/right_hand/compliance_planner``, ``/right_hand/*`` and ``/*/compliance_planner``, not
    ``compliance_planner`` (that is ``/compliance_planner``, the node at the root).

    :param key: the key.
    :param full_name: the node's full name, ``/<namespace>/<node>``.
    """
    if not isinstance(key, str) or not key:
        return False
    pattern = key.strip('/').split('/')
    name = [t for t in full_name.strip('/').split('/') if t]
    return _tokens_match(pattern, name)


def _tokens_match(pattern: list[str], name: list[str]) -> bool:
    if not pattern:
        return not name
    head, rest = pattern[0], pattern[1:]
    if head == '**':
        return any(_tokens_match(rest, name[i:]) for i in range(len(name) + 1))
    return bool(name) and head in ('*', name[0]) and _tokens_match(rest, name[1:])


def full_node_name(node_name: str) -> str:
    """Return the full name of a node named so (``right_hand/compliance_planner``: with '/')."""
    return '/' + node_name.strip('/')


def node_keys(data: Any, node_name: str, *, full_name: str | None = None) -> list[str]:
    """
    Return the keys of a ``ros__parameters`` document that a node named ``node_name`` reads.

    With ``full_name`` (the node's full name, when known: a node's own recording names it),
    the keys rcl gives that node (:func:`key_matches`), in the file's order; when the file has
    none of them, those for ``node_name`` below (:func:`read_keys` tells which).

    For ``node_name`` with a namespace (``right_hand/compliance_planner``), the keys rcl gives
    that node. For a bare ``node_name``: ``/**``, ``/**/<node>``, ``/*``, ``<node>`` and
    ``/<node>``, in the file's order (rcl reads them all, a later one's values winning:
    ``/**`` after ``<node>`` overrides it); without ``<node>``, ``/<node>`` and ``/*``, the
    one key of a namespaced node, ``/<namespace>/<node>``, as well, as a node started in that
    namespace reads it (:func:`namespaced_key` tells them apart).

    :param data: the parsed file.
    :param node_name: the node key.
    :param full_name: the full name of the node whose keys are read first.
    :raises YamlFileError: when the document is not a mapping, has no key for the node
        (naming the keys it has) or has several namespaced ones.
    """
    return read_keys(data, node_name, full_name=full_name)[0]


def read_keys(data: Any, node_name: str, *, full_name: str | None = None
              ) -> tuple[list[str], bool]:
    """
    Return (:func:`node_keys`, whether they are ``node_name``'s in place of ``full_name``'s).

    The second is True when ``full_name`` is given, the file has none of its keys, and the
    keys for ``node_name`` were read instead (a bare-keyed file for a namespaced recording);
    never a key of another namespace than ``full_name``'s or, when ``node_name`` names one
    (``--node-name left_hand/compliance_planner``: the user's choice), ``node_name``'s.

    :raises YamlFileError: as :func:`node_keys`.
    """
    if not isinstance(data, dict):
        raise YamlFileError('a parameter file must be a mapping')
    if full_name is None:
        return _lenient_keys(data, node_name), False
    keys = [k for k in data if key_matches(k, full_name)]
    if keys:
        return keys, False
    if full_name == full_node_name(node_name):
        _no_key(data, full_name.lstrip('/'))
    # (refused: the keys of the node that recorded, not of node_name's the fallback reads)
    return _lenient_keys(data, node_name, namespaced=False, refused=full_name), True


def _lenient_keys(data: dict, node_name: str, *, namespaced: bool = True,
                  refused: str | None = None) -> list[str]:
    if '/' in node_name.strip('/'):  # a namespace given: the keys rcl gives that node alone
        keys = [k for k in data if key_matches(k, full_node_name(node_name))]
        if not keys:
            _no_key(data, refused or node_name.strip('/'))
        return keys
    plain = (node_name, '/' + node_name, '/*')
    own = ('/**', '/**/' + node_name, *plain)
    spaced = []
    if namespaced and not any(k in plain for k in data):
        spaced = [k for k in data if isinstance(k, str) and k.startswith('/')
                  and k not in own and k.rsplit('/', 1)[-1] == node_name]
        if len(spaced) > 1:
            example = spaced[0].strip('/')
            raise YamlFileError(f'{len(spaced)} namespaced keys for {node_name} '
                                f'({", ".join(map(repr, spaced))}): keep one, or name the '
                                f'node with its namespace (--node-name {example})')
    keys = [k for k in data if k in own or k in spaced]
    if not keys:
        _no_key(data, refused or node_name)
    return keys


def _no_key(data: dict, node_name: str) -> None:
    found = ', '.join(repr(k) for k in list(data)[:10]) or 'none'
    raise YamlFileError(f'no parameters for the node {node_name}: its top-level key must '
                        f'be {node_name}: or /**: with ros__parameters: under it; the file '
                        f'has {found}')


def namespaced_key(key: str, node_name: str) -> bool:
    """Return whether a key of :func:`node_keys` is a namespaced node's (the fallback)."""
    return key not in ('/**', '/**/' + node_name, '/*', node_name, '/' + node_name)


def root_key(key: str, node_name: str) -> bool:
    """Return whether a key names the node at the root (``<node>``, ``/<node>``, ``/*``)."""
    return key in (node_name, '/' + node_name, '/*')


def node_parameters(data: Any, node_name: str, *, full_name: str | None = None
                    ) -> dict[str, Any]:
    """
    Return the parameters a node named ``node_name`` reads from a ``ros__parameters`` document.

    Every key of :func:`node_keys`, flattened into dotted names as rclpy gives them
    (``{'hand': {'fingers': [...]}}`` is ``'hand.fingers'``) and merged as rcl merges them
    (:func:`merge_entries`).

    :param data: the parsed file.
    :param node_name: the node key.
    :param full_name: as for :func:`node_keys`.
    :return: name -> value.
    :raises YamlFileError: as :func:`node_entries` does.
    """
    return merge_entries(node_entries(data, node_name, full_name=full_name))


def node_entries(data: Any, node_name: str, *, full_name: str | None = None
                 ) -> list[tuple[str, dict[str, Any]]]:
    """
    Return (key, its parameters flattened) for each key of :func:`node_keys`, in file order.

    :param data: the parsed file.
    :param node_name: the node key.
    :param full_name: as for :func:`node_keys`.
    :raises YamlFileError: as :func:`node_keys` does, and for a key without a
        ``ros__parameters`` mapping or a parameter name that is not a string.
    """
    out = []
    for key in node_keys(data, node_name, full_name=full_name):
        node = data[key]
        if not (isinstance(node, dict) and isinstance(node.get('ros__parameters'), dict)):
            under = (', '.join(repr(k) for k in list(node)[:10]) or 'nothing'
                     if isinstance(node, dict) else f'a {type(node).__name__}')
            raise YamlFileError(f'{key!r} needs a ros__parameters: mapping under it; it has '
                                f'{under}')
        flat: dict[str, Any] = {}
        _flatten(node['ros__parameters'], '', flat)
        out.append((key, flat))
    return out


def merge_entries(entries: Iterable[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """
    Merge (key, parameters) entries of one or several files as rcl merges them.

    One entry per key (``<node>`` and ``/<node>`` are two: checked against rclpy), in the
    order the keys first appear, a later file's values replacing an entry's (an array
    whole); then the entries in that order, a later one's values winning.
    """
    merged: dict[str, dict[str, Any]] = {}
    for key, values in entries:
        merged.setdefault(key, {}).update(values)
    out: dict[str, Any] = {}
    for values in merged.values():
        out.update(values)
    return out


def _flatten(tree: dict, prefix: str, out: dict) -> None:
    for k, v in tree.items():
        if not isinstance(k, str):
            raise YamlFileError(f'{prefix}{k!r}: a parameter name must be a string (a YAML '
                                f'key, got {type(k).__name__})')
        if isinstance(v, dict):
            _flatten(v, f'{prefix}{k}.', out)
        else:
            out[prefix + k] = v
