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

"""Errors raised by compliance_planner; every one derives from CompliancePlannerError."""


class CompliancePlannerError(Exception):
    """Raised for any problem that compliance_planner detects and can explain."""


class ShapeError(CompliancePlannerError, ValueError):
    """Raised when an array has the wrong shape or size."""

    def __init__(self, what: str, expected: object, got: object) -> None:
        super().__init__(f'{what}: expected {expected}, got {got}')
        self.what = what
        self.expected = expected
        self.got = got


class InputError(CompliancePlannerError, ValueError):
    """Raised when an input value is invalid (NaN, asymmetric, unknown name, ...)."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f'{field}: {problem}')
        self.field = field
        self.problem = problem


def undecodable(topic: str, error: object) -> InputError:
    """
    Return the error of an input whose bytes no decoder reads.

    The node and the offline replay reject such a message with this same reason.

    :param topic: the input, as the node names it (``joint_states``).
    :param error: the decoder's error.
    """
    return InputError(topic, f'message does not decode: {error}')


def closest_name(name: str, known) -> str | None:
    """Return the known name closest to a misspelt one (a typo, a trailing space), or None."""
    import difflib
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.75)
    return close[0] if close else None


def named_with_closest(name: str, known) -> str:
    """Return ``'name'``, with `` (did you mean 'x'?)`` when a known name is close."""
    close = closest_name(name, known)
    return f'{name!r}' + (f' (did you mean {close!r}?)' if close else '')


class GraspFileError(InputError):
    """Raised when a grasp file cannot be read or one of its fields is invalid."""


class KinematicsModelError(CompliancePlannerError):
    """Raised when a hand model or hand configuration is invalid."""
