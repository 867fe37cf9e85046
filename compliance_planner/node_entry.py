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
The ``compliance_planner_node`` console script's entry point, kept free of imports.

A Ctrl-C while the node's modules (rclpy, Pinocchio, numpy) are still being imported ends the
process quietly, exit code 0 as for a Ctrl-C once the node runs, instead of with a traceback:
this module imports nothing itself, so the console script reaches :func:`main` at once. (A
Ctrl-C that lands while the interpreter itself starts, before any of this runs, is Python's.)
"""


def main() -> int:
    """Run :func:`compliance_planner.planner_node.main`; a Ctrl-C in its imports ends quietly."""
    try:
        from compliance_planner.planner_node import main as node_main
        return node_main()
    except KeyboardInterrupt:
        return 0
