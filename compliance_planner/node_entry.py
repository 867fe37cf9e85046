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
this module imports nothing but ``signal`` and ``sys`` itself, so the console script reaches
:func:`main` at once, and :func:`main` holds a Ctrl-C back until the imports are done (a
KeyboardInterrupt inside a C extension's import, numpy's, comes out as an ImportError:
"PyCapsule_Import could not import module datetime"); a second Ctrl-C gets through (an
import that hangs). Called where rclpy is imported already, or off the main thread, it leaves
the signals alone. (A Ctrl-C that lands while the interpreter itself starts, before any of
this runs, is Python's.)
"""

import signal
import sys


def main() -> int:
    """Run :func:`compliance_planner.planner_node.main`; a Ctrl-C in its imports ends quietly."""
    interrupted = []

    def hold(signum, frame):  # a second Ctrl-C gets through: an import that hangs
        interrupted.append(signum)
        if len(interrupted) > 1:
            raise KeyboardInterrupt

    previous = None
    if 'rclpy' not in sys.modules:  # (else imported already, and its handlers may be in)
        try:
            previous = signal.signal(signal.SIGINT, hold)
        except ValueError:  # not the main thread: signals are not ours to take
            previous = None
    try:
        from compliance_planner.planner_node import main as node_main
    except (KeyboardInterrupt, ImportError):
        if not interrupted:
            raise
        return 0  # (the second Ctrl-C, or an import it broke: numpy's ImportError)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if interrupted:
        return 0
    try:
        return node_main()
    except KeyboardInterrupt:
        return 0


if __name__ == '__main__':
    sys.exit(main())
