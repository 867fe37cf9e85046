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
from typing import Any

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
