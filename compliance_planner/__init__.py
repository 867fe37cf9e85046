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

"""compliance_planner: task-based compliance planning for multi-fingered hands."""

__version__ = '0.1.0'


def __getattr__(name: str):
    """Load the public API lazily so that importing the package stays cheap."""
    import importlib
    if name.startswith('__'):
        raise AttributeError(name)
    api = importlib.import_module('compliance_planner.api')
    if name in api.__all__:
        return getattr(api, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
