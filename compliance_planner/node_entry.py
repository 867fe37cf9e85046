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
this module imports nothing but ``signal`` itself, so the console script reaches :func:`main`
at once, and :func:`main` holds a Ctrl-C back until the imports are done (a KeyboardInterrupt
inside a C extension's import, numpy's, comes out as an ImportError: "PyCapsule_Import could
not import module datetime"). (A Ctrl-C that lands while the interpreter itself starts,
before any of this runs, is Python's.)
"""

import signal


def main() -> int:
    """Run :func:`compliance_planner.planner_node.main`; a Ctrl-C in its imports ends quietly."""
    interrupted = []
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    try:
        from compliance_planner.planner_node import main as node_main
    finally:
        signal.signal(signal.SIGINT, previous)
    if interrupted:
        return 0
    try:
        return node_main()
    except KeyboardInterrupt:
        return 0
