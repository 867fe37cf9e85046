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
The ``compliance-planner`` command: thin argparse adapters over the library API.

Exit status: 0 ok, 1 infeasible (the nearest plan is still printed), 2 bad input.
"""

import argparse
import json
import math
import os
import sys
from typing import Sequence

from compliance_planner.errors import (
    CompliancePlannerError, GraspFileError, InputError, ShapeError,
)
from compliance_planner.spatial import PSD_FLOOR
import numpy as np

EXIT_OK = 0
EXIT_INFEASIBLE = 1
EXIT_BAD_INPUT = 2
#: Exit status when stdout's reader went away (``| head``), as 128 + SIGPIPE in a shell.
EXIT_PIPE_CLOSED = 141
#: Exit status after a Ctrl-C, as 128 + SIGINT in a shell.
EXIT_INTERRUPTED = 130
#: Most points ``scan --line`` evaluates (each is a plan).
MAX_SCAN_STEPS = 100_000

#: The node's default name (the key of the bundled parameter files).
NODE_NAME = 'compliance_planner'
#: ``--hand`` given more than once.
HAND_REPEAT_HELP = ('repeat to layer files in order, as the node layers its --params-file '
                    "(per node key, a later file's values win), e.g. --hand "
                    'config/allegro_right.yaml --hand config/presets/allegro_left.yaml')
#: ``--node-name`` of the commands that read a hand file.
NODE_NAME_HELP = ('the node whose keys of the --hand files are read, with its namespace if '
                  'any: right_hand/compliance_planner reads /**, /**/compliance_planner and '
                  '/right_hand/compliance_planner (a file with keys for two hands needs it); '
                  f'default {NODE_NAME}: its keys at the root, or else the one namespaced key '
                  'of a file')

_SIGN = {'zero': '0', 'positive': '+', 'negative': '-', 'free': '+-'}


def _json_default(o):
    """Convert numpy values for json.dumps."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f'not JSON serializable: {type(o).__name__}')


def _clean(o):
    """Return o with numpy values as Python's and non-finite floats as None (strict JSON)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, (np.floating, np.integer)):
        return _clean(o.item())
    return o


#: Characters per write of a JSON output (see :func:`print_json`).
_WRITE_PIECE = 1 << 20


def print_json(data: dict, out=None) -> None:
    """Print one JSON object."""
    out = out or sys.stdout
    # one pass over the data (a 100,000-point scan is hundreds of MB of JSON)
    text = json.dumps(_clean(data), indent=2, allow_nan=False, default=_json_default) + '\n'
    # written in pieces: one write of many MB into a pipe whose reader goes away (`| head`)
    # comes back short without an error, so the command ended with 0 on a cut output; a
    # later piece meets the closed pipe (BrokenPipeError: exit EXIT_PIPE_CLOSED)
    for i in range(0, len(text), _WRITE_PIECE):
        out.write(text[i:i + _WRITE_PIECE])


def format_sign_table(analysis) -> str:
    """
    Return B's sign pattern as the paper prints it (eq. 13, 16): one row per element.

    :param analysis: an :class:`~compliance_planner.planning.Analysis`.
    """
    width = max([len(c) for c in analysis.columns] + [3])
    name_w = max(len(e) for e in analysis.elements)
    lines = [' ' * (name_w + 2) + ' '.join(c.rjust(width) for c in analysis.columns)
             + '  class']
    Bs = analysis.B * analysis.row_scale[:, None]
    tol = 1e-9 * float(np.max(np.abs(Bs))) if Bs.size else 0.0
    for i, e in enumerate(analysis.elements):
        cells = []
        for v in Bs[i]:
            cells.append(('+' if v > tol else '-' if v < -tol else '0').rjust(width))
        cls = analysis.classification[e]
        lines.append(f'{e.ljust(name_w)}  ' + ' '.join(cells) + f'  {cls}')
    lines.append(f'rank {analysis.rank} of {len(analysis.elements)} elements, '
                 f'{len(analysis.columns)} planned springs'
                 + (f', passive: {", ".join(analysis.passive_columns)}'
                    if analysis.passive_columns else ''))
    if not analysis.columns:
        lines.append('no spring to plan (every contact is passive): the classes say what '
                     'planning can change, which is nothing here; `forward` gives the K_o of '
                     'the passive springs')
    return '\n'.join(lines)


def format_matrix_pattern(analysis) -> str:
    """Return the n x n pattern of what each element can be: 0, +, - or +-."""
    axes = analysis.axes
    n = len(axes)
    grid = [[''] * n for _ in range(n)]
    k = 0
    for i in range(n):
        for j in range(i, n):
            s = _SIGN[analysis.classification[analysis.elements[k]]]
            grid[i][j] = grid[j][i] = s
            k += 1
    lines = ['      ' + ''.join(a.rjust(5) for a in axes)]
    for i, a in enumerate(axes):
        lines.append(a.ljust(6) + ''.join(c.rjust(5) for c in grid[i]))
    return '\n'.join(lines)


def _format_matrix(M: np.ndarray, axes, dont_care: np.ndarray | None = None) -> str:
    """Return a matrix as rows of 12-wide columns; ``dont_care`` elements printed as ``-``."""
    lines = ['       ' + ''.join(a.rjust(12) for a in axes)]
    for i, (a, row) in enumerate(zip(axes, M)):
        lines.append(a.ljust(7) + ''.join(
            '-'.rjust(12) if dont_care is not None and dont_care[i, j] else f'{v:12.5g}'
            for j, v in enumerate(row)))
    return '\n'.join(lines)


def _culprit_lines(culprits) -> list[str]:
    """
    Return the culprits' reasons, those that share one said once for all of them.

    A reason is ``<element> <why>[; <asked> was asked, <nearest> is the nearest]``; culprits
    with the same ``<why>`` (e.g. too few independent springs, for every requested element)
    get one line naming them all, then one line each with the asked and nearest values.
    """
    groups: dict[str, list] = {}
    for c in culprits:
        why = c.reason[len(c.element):] if c.reason.startswith(c.element) else c.reason
        cut = why.rfind('; ')
        if cut >= 0 and ' was asked' in why[cut:]:
            why = why[:cut]
        groups.setdefault(why, []).append(c)
    lines = []
    for why, group in groups.items():
        if len(group) == 1:
            lines.append(f'  - {group[0].reason}')
            continue
        names = ', '.join(c.element for c in group)
        lines.append(f'  - {names}{why}:' if why.startswith(':') else f'  - {names}:{why}:')
        width = max(len(c.element) for c in group)
        lines += [f'      {c.element:<{width}}  {c.desired:.6g} asked, {c.achieved:.6g} the '
                  'nearest' for c in group]
    return lines


def format_plan(result) -> str:
    """Return a readable summary of a plan."""
    lines = ['feasible: ' + ('yes' if result.feasible else 'no (nearest plan below)'), '',
             'springs (N/m; tz N*m/rad):']
    for name, v in result.springs.items():
        lines.append(f'  {name:<24} {v:12.6g}')
    dont_care = np.asarray(result.weights) == 0.0
    lines += ['', 'desired stiffness (N/m, N/rad, N*m/rad; compliance frame'
              + ('; - = weight 0, not planned' if dont_care.any() else '') + '):',
              _format_matrix(result.desired_stiffness, result.axes,
                             dont_care if dont_care.any() else None),
              '', 'achieved stiffness (compliance frame):',
              _format_matrix(result.achieved_stiffness, result.axes)]
    if result.culprits:
        lines += ['', 'culprits:'] + _culprit_lines(result.culprits)
    if result.missing_springs:
        lines.append(f'\nthe requested elements need {result.missing_springs} more independent '
                     'springs to be set freely')
    if result.ranges is not None:
        lines += ['', 'achievable ranges:']
        lines[-1] = 'achievable ranges (N/m, N/rad, N*m/rad; compliance frame):'
        for e, (lo, hi) in result.ranges.items():
            lines.append(f'  {e:<8} [{lo:.6g}, {hi:.6g}]')
    return '\n'.join(lines)


def add_hand_options(p: argparse.ArgumentParser, *, bounds: bool = False) -> None:
    """
    Add ``--hand`` and ``--joint-positions`` (contacts given on the fingers) to a subcommand.

    :param p: the subcommand's parser.
    :param bounds: the hand's limits also bound the springs (``plan``).
    """
    p.add_argument('--hand', action='append', metavar='HAND_FILE',
                   help='hand configuration (ros__parameters YAML): contacts may be '
                        'given as {finger, link_offset, normal}'
                        + ('; its limits bound the springs' if bounds else '') + '; '
                        + HAND_REPEAT_HELP)
    p.add_argument('--joint-positions', metavar='Q_FILE',
                   help='YAML or JSON mapping joint name to radians (with --hand)')
    p.add_argument('--node-name', default=NODE_NAME, help='with --hand: ' + NODE_NAME_HELP)


def load_grasp_args(args):
    """
    Return (grasp, hand or None) of a subcommand with :func:`add_hand_options`.

    :raises CompliancePlannerError: when only one of the two options is given.
    """
    if (args.hand is None) != (args.joint_positions is None):
        raise CompliancePlannerError('--hand and --joint-positions go together')
    if args.hand is None:
        from compliance_planner.grasp_file import load_grasp
        notes = []
        g = load_grasp(args.file, notes=notes)
        warn_frame_defaults(args.file, notes)
        return g, None
    from compliance_planner.gains_command import load_hand_grasp
    g, hand, _ = load_hand_grasp(args.file, args.hand, args.joint_positions,
                                 node_name=args.node_name)
    return g, hand


def warn_frame_defaults(path, notes) -> None:
    """Warn about the frames a grasp file left to their defaults (:func:`frame_defaults`)."""
    for note in notes:
        print(f'compliance-planner: warning: {path}: {note}', file=sys.stderr)


#: Below this grasp length (m) a soft finger's torsion column, O(1) in the rotational rows
#: whatever the size, outweighs the translational ones once rows are scaled by 1/L^2:
#: plans of such grasps were measured wrong from about 0.3 mm down.
SMALL_SOFT_GRASP_M = 1e-3


def _warn_small_soft_grasp(grasp) -> None:
    """Warn when planned torsion springs meet a grasp too small for the row scaling."""
    from compliance_planner.grasp import grasp_length
    soft = any(c.model == 'soft_finger' and not c.passive for c in grasp.contacts)
    if grasp.space != 'spatial' or not soft:
        return
    length = grasp_length(grasp)
    if length < SMALL_SOFT_GRASP_M:
        print(f'compliance-planner: warning: soft-finger torsion springs in a grasp of '
              f'{length:.3g} m (below {SMALL_SOFT_GRASP_M:g} m): the planner '
              'scales the rows of B by the grasp length, and at this size the torsion '
              'columns outweigh the others, so its classification and plan may be wrong '
              '(give the contacts in a larger unit, or model them as point_with_friction)',
              file=sys.stderr)


def warn_zero_weights(grasp, path: str) -> None:
    """Warn when every weight is 0: no element is asked for, and any springs meet it."""
    if grasp.weights is not None and not np.any(np.asarray(grasp.weights) != 0.0):
        print(f'compliance-planner: warning: {path}: weights: every weight is 0: no element of '
              'K_o is asked for, so any springs meet it (the plan is the least ones)',
              file=sys.stderr)


def _warn_passive_bounds(grasp) -> None:
    """Warn about bounds on passive contacts: their springs are fixed, so bounds do nothing."""
    for i, c in enumerate(grasp.contacts):
        if c.passive and (c.lower is not None or c.upper is not None):
            print(f'compliance-planner: warning: contacts[{i}] ({c.name!r}) has bounds and a '
                  'fixed stiffness: its springs are passive (not planned), so the bounds are '
                  'not used', file=sys.stderr)


def warn_grasp(grasp) -> None:
    """Print the warnings about a grasp that plans, but maybe not as its author meant."""
    _warn_small_soft_grasp(grasp)
    _warn_passive_bounds(grasp)


def _cmd_analyze(args) -> int:
    from compliance_planner.api import analyze
    g = load_grasp_args(args)[0]
    warn_grasp(g)
    a = analyze(g)
    if args.json:
        print_json(a.to_dict())
    else:
        print(format_sign_table(a))
        print()
        print(format_matrix_pattern(a))
    return EXIT_OK


def _warn_moment_imbalance(grasp, consequence: str) -> None:
    """Warn when the contact forces are not in moment balance about the compliance centre."""
    from compliance_planner.stiffness_mapping import preload_moment_imbalance
    m = preload_moment_imbalance(grasp)
    if m is not None:  # eq. 4's preload term is then asymmetric: say why
        print('compliance-planner: warning: the contact forces are not in moment balance '
              'about the compliance centre (net moment '
              + ', '.join(f'{v:.6g}' for v in m) + f' N*m, compliance frame): {consequence}',
              file=sys.stderr)


def _cmd_forward(args) -> int:
    from compliance_planner.api import forward
    g = load_grasp_args(args)[0]
    with np.errstate(over='ignore', invalid='ignore'):  # an overflow is said below
        r = forward(g)
    if not np.isfinite(r.stiffness).all():
        raise InputError('contacts', 'K_o overflows (fixed springs, preloads or lever arms '
                                     'too large for doubles)')
    _warn_moment_imbalance(g, 'the preload term of eq. 4, and K_o, are not symmetric')
    if args.json:
        print_json({'elements': list(r.elements), 'stiffness': r.stiffness.tolist(),
                    'spring_stiffness': r.spring_stiffness.tolist(),
                    'preload_stiffness': r.preload_stiffness.tolist()})
    else:
        print('K_o (compliance frame):')
        print(_format_matrix(r.stiffness, g.axes))
        if np.any(r.preload_stiffness):
            print('\nof which the preload term of eq. 4:')
            print(_format_matrix(r.preload_stiffness, g.axes))
    return EXIT_OK


def desired_not_psd_warning(grasp) -> str | None:
    """
    Return a warning when the desired K_o can be no spring's: not PSD, no preloads, all weighed.

    Springs >= 0 and passive springs give a PSD K_o; only preload forces (eq. 4) can make it
    indefinite. A desired K_o with an eigenvalue below zero (beyond 1e-9 of its largest
    magnitude) is then unreachable as a whole, whatever the contacts: most likely a sign
    error. With zero weights (don't-care elements) the asked matrix need not be PSD.

    :param grasp: the grasp, with its desired stiffness and weights.
    """
    K = grasp.desired_stiffness
    W = grasp.weights
    if K is None or any(c.force is not None for c in grasp.contacts) or (
            W is not None and not np.all(np.asarray(W) > 0.0)):
        return None
    K = np.asarray(K, dtype=float)
    try:
        w_min = float(np.linalg.eigvalsh(0.5 * K + 0.5 * K.T)[0])
    except np.linalg.LinAlgError:  # entries near the largest double: the plan says why
        return None
    if not w_min < -max(1e-9 * float(np.abs(K).max(initial=0.0)), PSD_FLOOR):
        return None
    return (f'the desired stiffness is not positive semi-definite (smallest eigenvalue '
            f'{w_min:.6g}): springs >= 0 without preloads give only PSD stiffnesses, so it '
            'cannot be reached as a whole (a sign error?); the nearest plan follows')


def _cmd_plan(args) -> int:
    from compliance_planner.api import plan
    upper = None
    rigid = {}
    g, hand = load_grasp_args(args)
    if hand is not None:  # the hand's limits bound the springs
        from compliance_planner.gains_command import rigid_fingers, spring_bounds
        bounds = spring_bounds(g, hand)
        upper = np.array([bounds[s] for s in g.spring_names(passive=False)])
        rigid = rigid_fingers(g, hand)
    warning = desired_not_psd_warning(g)
    if warning:
        print(f'compliance-planner: warning: {warning}', file=sys.stderr)
    warn_zero_weights(g, args.file)
    warn_grasp(g)
    _warn_moment_imbalance(g, 'the preload term of eq. 4 is not symmetric; the plan uses '
                              'its symmetric part')
    r = plan(g, ranges=args.ranges, upper=upper)
    if args.json:
        out = r.to_dict()
        if hand is not None:  # what the hand's fingers can be: rigid where they cannot move
            out['realizable'] = not rigid
            out['rigid_directions'] = {f: d.tolist() for f, d in rigid.items()}
        print_json(out)
    else:
        print(format_sign_table(r.analysis))
        print()
        print(format_plan(r))
    if rigid:
        from compliance_planner.gains_command import rigid_message
        for f, dirs in rigid.items():
            n = len(hand.finger(f).joints)
            print(f'compliance-planner: {rigid_message(f, dirs, n)}', file=sys.stderr)
    return EXIT_OK if r.feasible and not rigid else EXIT_INFEASIBLE


def _cmd_scan(args) -> int:
    from compliance_planner.api import scan_centers
    g = load_grasp_args(args)[0]
    warn_zero_weights(g, args.file)
    warn_grasp(g)
    dim = 2 if g.space == 'planar' else 3
    if args.line:
        if len(args.line) != 2 * dim:
            raise InputError('--line', f'expected {2 * dim} values (start and end, {dim} each) '
                                       f'for a {g.space} grasp, got {len(args.line)}')
        if not 1 <= args.steps <= MAX_SCAN_STEPS:
            raise InputError('--steps', f'expected 1 to {MAX_SCAN_STEPS}, got {args.steps}')
        start = np.array(args.line[:dim], dtype=float)
        stop = np.array(args.line[dim:2 * dim], dtype=float)
        positions = np.linspace(start, stop, args.steps)
    else:
        if len(args.point) % dim:
            raise InputError('--point', f'expected {dim} values per point for a {g.space} '
                                        f'grasp, got {len(args.point)} values')
        positions = np.array(args.point, dtype=float).reshape(-1, dim)
    if not np.all(np.isfinite(positions)):
        raise InputError('--line' if args.line else '--point', 'holds a NaN or inf')
    entries = scan_centers(g, positions)
    if args.json:
        print_json({'candidates': [e.to_dict() for e in entries]})
    else:
        for e in entries:
            where = ', '.join(f'{v:.4g}' for v in e.position)
            names = [c.element for c in e.culprits]  # the largest misses first
            more = f' and {len(names) - 5} more' if len(names) > 5 else ''
            state = ('plannable' if e.feasible else
                     f'not plannable: {len(names)} element{"s" if len(names) != 1 else ""} '
                     'missed: ' + ', '.join(names[:5])
                     + more)
            print(f'[{where}]  {state}')
    return EXIT_OK if any(e.feasible for e in entries) else EXIT_INFEASIBLE


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``compliance-planner``."""
    parser = argparse.ArgumentParser(
        prog='compliance-planner',
        description='Plan fingertip springs for a desired operational stiffness (offline).')
    sub = parser.add_subparsers(dest='command', required=True)
    grasp_help = 'grasp file (YAML; README "Grasp files")'
    json_help = 'print one JSON object'
    bad = f'{EXIT_BAD_INPUT} bad input (the file, field and problem on stderr).'
    p = sub.add_parser(
        'analyze', help="B, its sign pattern and each element's class",
        description="B of eq. 10, its sign pattern and each element's class (free, positive, "
                    f'negative, zero). Exit status: {EXIT_OK} ok, {bad}')
    p.add_argument('file', help=grasp_help)
    p.add_argument('--json', action='store_true', help=json_help)
    add_hand_options(p)
    p.set_defaults(func=_cmd_analyze)
    p = sub.add_parser(
        'forward', help="K_o from the contacts' springs and forces",
        description="K_o = G^T K_f G (eq. 5) of the contacts' springs, plus the geometric "
                    'term of their forces (eq. 4). Exit status: '
                    f'{EXIT_OK} ok, {bad}')
    p.add_argument('file', help=grasp_help + ', every contact with its stiffness')
    p.add_argument('--json', action='store_true', help=json_help)
    add_hand_options(p)
    p.set_defaults(func=_cmd_forward)
    p = sub.add_parser(
        'plan', help='springs for the desired stiffness',
        description='Springs K_ff >= 0 (within their bounds) for the desired K_o (eq. 10); '
                    'when it cannot be reached, the nearest plan and the elements that miss '
                    f'it, each with the reason. Exit status: {EXIT_OK} feasible, '
                    f'{EXIT_INFEASIBLE} infeasible (the nearest plan is still printed), {bad}')
    p.add_argument('file', help=grasp_help + ', with desired_stiffness')
    p.add_argument('--json', action='store_true', help=json_help)
    p.add_argument('--ranges', action='store_true', help="each element's achievable range")
    add_hand_options(p, bounds=True)
    p.set_defaults(func=_cmd_plan)
    p = sub.add_parser(
        'scan', help='which compliance centres make the desired K_o plannable',
        description='Plan the desired K_o about each candidate compliance centre (the '
                    f"grasp's contacts fixed). Exit status: {EXIT_OK} when at least one "
                    f'candidate is feasible, {EXIT_INFEASIBLE} when none is, {bad}')
    p.add_argument('file', help=grasp_help + ', with desired_stiffness')
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument('--line', nargs='+', type=float, metavar='V',
                       help='start and end position (2 x 3 values; planar 2 x 2)')
    group.add_argument('--point', nargs='+', type=float, metavar='V', action='extend',
                       help='candidate positions, 3 values each (planar 2)')
    p.add_argument('--steps', type=int, default=11,
                   help='points along --line, its ends included (default 11, at most '
                        f'{MAX_SCAN_STEPS:,}; 1: the start point only)')
    p.add_argument('--json', action='store_true', help=json_help)
    add_hand_options(p)
    p.set_defaults(func=_cmd_scan)
    _add_extensions(sub)
    return parser


def _add_extensions(sub) -> None:
    """Register the subcommands that live in other modules (gains, report, replay)."""
    for module_name in ('compliance_planner.gains_command', 'compliance_planner.report',
                        'compliance_planner.replay'):
        try:
            module = __import__(module_name, fromlist=['add_parser'])
        except ImportError as exc:
            if exc.name != module_name:
                raise
            continue
        module.add_parser(sub)


def _naming_the_file(exc: CompliancePlannerError, args) -> str:
    """
    Return an error's text, naming the command's grasp file when the error does not.

    Reading a file names it (``GraspFileError``); a check after it (planning, forward, the
    hand) raises an ``InputError`` or ``ShapeError`` naming the field alone.
    """
    text = str(exc)
    file = getattr(args, 'file', None)
    head = text.split(': ', 1)[0]
    values = [v for v in vars(args).values() if isinstance(v, (str, os.PathLike)) and str(v)]
    for v in vars(args).values():  # --hand repeated: each file, and how they are named
        if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            values += v + [' + '.join(v)]
    given = {os.path.abspath(str(v)) for v in values}
    if (isinstance(file, str) and file and isinstance(exc, (InputError, ShapeError))
            and not isinstance(exc, GraspFileError) and not text.startswith('-')  # an option
            # (one naming a file already: the hand's, the joint positions', any on disk)
            and os.path.abspath(head) not in given and not os.path.exists(head)):
        return f'{file}: {text}'
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # numpy's overflow warnings name internal lines on stderr; each command judges what
        # overflowed itself (an infeasible plan, an error naming the field)
        with np.errstate(all='ignore'):
            return args.func(args)
    except CompliancePlannerError as exc:
        print(f'compliance-planner: error: {_naming_the_file(exc, args)}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # Ctrl-C: the command stops, without a traceback
        print('compliance-planner: interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `| head`: the reader is gone, nothing to report to it
        # Python would complain again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_PIPE_CLOSED


if __name__ == '__main__':
    sys.exit(main())
