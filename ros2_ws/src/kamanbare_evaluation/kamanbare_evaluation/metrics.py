"""How well a run did the job, from the sim's ground truth and the robot's own reports (ROS-free).

One definition for both ways of running a scenario: the graph run reads its inputs from the bag
(``ground_truth/odom``, ``ground_truth/claws``, ``mission/status``, ``/diagnostics``), the offline
run records the same series in process (:mod:`kamanbare_evaluation.offline`). Inputs, in sim seconds:

* ``odom``: ``[(t, x, y, z, (qx, qy, qz, qw)), ...]``: the body's true pose (world frame, z up);
* ``claws``: ``[(t, {claw name: state}), ...]``: the sim's claw states, 0 free, 1 gripping bark,
  2 slipped (lost its grip; stays 2 until the claw has been opened again);
* ``status``: Mission Control's status dicts (``stamp``, ``state``, ``reason``, ``velocity_mps``);
* ``diag``: ``[(t, status name, level, message), ...]`` from /diagnostics (0 OK, 1 WARN, 2 ERROR).

Definitions (constants below):

* **fall**: the true body height drops by at least ``FALL_DROP_M`` (0.10 m) within ``FALL_WINDOW_S``
  (0.2 s), i.e. faster than 0.5 m/s, 2.5 times the fastest speed any command can ask of the gait
  (0.2 m/s, Mission Control's ``max_speed_mps``; the gait itself climbs at a few cm/s). A body in
  free fall loses 0.10 m in 0.14 s, so any drop from a lost grip counts. Samples that start such a
  drop belong to one fall until a gap of more than ``FALL_MERGE_S`` (1 s) without one (a bounce on
  the ground is not a second fall). ``falls`` counts them; ``fall_events`` has each one's start time,
  start and lowest height.
* **min_gripping_claws**: the fewest claws gripping bark at any sample while the robot is on bark:
  from the first sample with at least two claws gripping to the end of the run (a fall that ends on
  the ground counts, with 0), or to the first Mission Control status whose state or reason names a
  ``dismount`` (letting go of the bark on purpose). None when no two claws ever gripped (flat
  ground, plain slope).
* **slips**: ground-truth grip losses: a claw's state changing to 2 (slipped). The sim publishes its
  claw states at 10 Hz and on every tick with a grip event, so no slip is missed.
* **stall**: while Mission Control commands motion (``velocity_mps`` not 0), the body makes less than
  ``STALL_PROGRESS_M`` (0.01 m) of progress for longer than ``STALL_TIME_S`` (5 s); for a command so
  slow that 0.01 m would take more than a quarter of that time to be covered at the commanded speed
  (below 0.008 m/s), the needed progress is ``STALL_FRACTION`` (0.25) of the distance the command
  asks for in ``STALL_TIME_S`` (at 0.001 m/s: 1.25 mm in 5 s). Progress is
  the true displacement along the body's forward axis (at the start of the interval), signed by the
  command: sliding back while commanded forward is no progress. **stalls_unreported** counts the
  stalls with no WARN or ERROR status from General Control (a /diagnostics name starting with
  ``general_control``) between the stall's start and ``REPORT_GRACE_S`` (1 s, General Control's
  diagnostics period) after its end; ``stall_events`` lists every stall with whether it was reported.
* **height_gain_m**: true body height at the end minus at the start.
* **climb_speed_mps**: true height gained over the time Mission Control is ``climbing``: the sum over
  every climbing interval of its height change over the sum of their durations.
* **descent_speed_mps**: the same over the ``descending`` intervals, positive downwards (a fall
  during one counts in it: read it with ``falls``).
* **body_lengths_per_s**: the climbing speed along the surface in body lengths (``BODY_LENGTH_M``
  0.28 m) per second: the straight-line true displacement over each climbing interval, summed, over
  their total duration (on a wall or trunk: the climb speed; on flat ground: the walking speed).

Speeds are None when the run had no such interval.

**Mission truth** (:func:`mission_verdict`, the run's ``mission_ok`` in both modes): a mission is
done only when the mission steps all succeeded (``mission_steps_ok``, Mission Control's own account)
*and* the ground truth agrees: no fall (above), and every inspection tagged with a height the robot
was at. An inspection's ``height_m`` (Mission Control's estimate, height above the start) is
compared with the true height gain at its stamp (body z then minus z at the first odometry sample)
where the height is a true height: on every world but flat ground, where Mission Control's
"height" is the distance walked. Tolerance ``INSPECTION_TOL_M`` (0.05 m) plus
``INSPECTION_TOL_FRACTION`` (20 %) of the true height gain: the gait odometry has been within
0.006 m over a 0.28 m wall climb, so only a wrong tag (the robot elsewhere, e.g. on the ground
after a drop) exceeds it. ``mission_failed_because`` lists every reason; without ground truth
(no bag) the verdict is the steps' and ``mission_truth`` says it was not checked.
"""


from __future__ import annotations

import math

import numpy as np

from kamanbare_description.model import BODY

BODY_LENGTH_M = BODY.x        # the model's body box length [m]
FALL_DROP_M = 0.10
FALL_WINDOW_S = 0.2
FALL_MERGE_S = 1.0
STALL_TIME_S = 5.0
STALL_PROGRESS_M = 0.01
STALL_FRACTION = 0.25
REPORT_GRACE_S = 1.0
GRIPPING, SLIPPED = 1.0, 2.0
REPORTER = 'general_control'
INSPECTION_TOL_M = 0.05
INSPECTION_TOL_FRACTION = 0.2


def forward_axis(q) -> np.ndarray:
    """The body's x axis (its head direction) in the world frame, from an xyzw quaternion."""
    x, y, z, w = q
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])


def falls(odom) -> list:
    """Fall episodes: [{'t', 'from_m', 'to_m'}] (t in the odometry's own time)."""
    if len(odom) < 2:
        return []
    t = np.array([r[0] for r in odom], float)
    z = np.array([r[3] for r in odom], float)
    end = np.searchsorted(t, t + FALL_WINDOW_S, side='right')
    starts = [i for i in range(len(t)) if z[i] - z[i:end[i]].min() >= FALL_DROP_M]
    events = []
    for i in starts:
        if events and t[i] - events[-1]['_last'] <= FALL_MERGE_S:
            ev = events[-1]
        else:
            ev = {'t': float(t[i]), 'from_m': float(z[i]), '_first': i}
            events.append(ev)
        ev['_last'] = float(t[i])
        ev['_end'] = int(end[i])
    out = []
    for ev in events:
        out.append({'t': ev['t'], 'from_m': ev['from_m'], 'to_m': float(z[ev['_first']:ev['_end']].min())})
    return out


def gripping_counts(claws) -> list:
    return [sum(1 for v in states.values() if v == GRIPPING) for _t, states in claws]


def min_gripping_claws(claws, status=()):
    counts = gripping_counts(claws)
    first = next((i for i, n in enumerate(counts) if n >= 2), None)
    if first is None:
        return None
    off = [t for t, s in _steps(status, 'state') if 'dismount' in str(s)]
    off += [t for t, r in _steps(status, 'reason') if 'dismount' in str(r)]
    t_off = min([t for t in off if t >= claws[first][0]], default=math.inf)
    on_bark = [n for (t, _s), n in zip(claws[first:], counts[first:]) if t < t_off]
    return int(min(on_bark)) if on_bark else None


def slips(claws) -> dict:
    """Per claw, how many times its state changed to slipped."""
    out, prev = {}, {}
    for _t, states in claws:
        for name, v in states.items():
            out.setdefault(name, 0)
            if v == SLIPPED and prev.get(name) != SLIPPED:
                out[name] += 1
            prev[name] = v
    return out


def _steps(status, key):
    """[(t, value)] of a status field, in time order."""
    rows = [(float(s['stamp']), s.get(key)) for s in status if isinstance(s.get('stamp'), (int, float))]
    rows.sort(key=lambda r: r[0])
    return rows


def state_intervals(status, state: str, t_end: float) -> list:
    """[(start, end)] during which Mission Control's status showed ``state``."""
    spans, start = [], None
    for t, s in _steps(status, 'state'):
        if s == state and start is None:
            start = t
        elif s != state and start is not None:
            spans.append((start, t))
            start = None
    if start is not None and t_end > start:
        spans.append((start, t_end))
    return spans


def _pose_at(t_odom, xyz, tq: float) -> np.ndarray:
    return np.array([np.interp(tq, t_odom, xyz[:, k]) for k in range(3)])


def speeds(odom, status) -> dict:
    out = {'climb_speed_mps': None, 'descent_speed_mps': None, 'body_lengths_per_s': None}
    if len(odom) < 2 or not status:
        return out
    t = np.array([r[0] for r in odom], float)
    xyz = np.array([r[1:4] for r in odom], float)
    for key, state, sign in (('climb_speed_mps', 'climbing', 1.0), ('descent_speed_mps', 'descending', -1.0)):
        dur = rise = along = 0.0
        for a, b in state_intervals(status, state, float(t[-1])):
            a, b = max(a, t[0]), min(b, t[-1])
            if b <= a:
                continue
            pa, pb = _pose_at(t, xyz, a), _pose_at(t, xyz, b)
            dur += b - a
            rise += pb[2] - pa[2]
            along += float(np.linalg.norm(pb - pa))
        if dur > 0:
            out[key] = sign * rise / dur
            if state == 'climbing':
                out['body_lengths_per_s'] = along / dur / BODY_LENGTH_M
    return out


def stalls(odom, status, diag) -> list:
    """Stall intervals: [{'t', 'end_t', 'reported', 'commanded_mps'}]."""
    if len(odom) < 2 or not status:
        return []
    cmds = [(t, float(v or 0.0)) for t, v in _steps(status, 'velocity_mps')]
    reports = sorted(t for t, name, level, _m in diag if level in (1, 2) and str(name).startswith(REPORTER))
    out, anchor, open_stall = [], None, None
    k = -1

    def close(t_end):
        a = open_stall['t']
        i = int(np.searchsorted(reports, a, side='left'))
        open_stall['end_t'] = float(t_end)
        open_stall['reported'] = bool(i < len(reports) and reports[i] <= t_end + REPORT_GRACE_S)
        out.append(open_stall)

    for t, x, y, z, q in odom:
        while k + 1 < len(cmds) and cmds[k + 1][0] <= t:
            k += 1
        v = cmds[k][1] if k >= 0 else 0.0
        p = np.array([x, y, z], float)
        if v == 0.0:
            if open_stall is not None:
                close(t)
                open_stall = None
            anchor = None
            continue
        if anchor is None or math.copysign(1.0, v) != anchor[3]:
            if open_stall is not None:
                close(t)
                open_stall = None
            anchor = (t, p, forward_axis(q), math.copysign(1.0, v))
            continue
        progress = anchor[3] * float(np.dot(p - anchor[1], anchor[2]))
        if progress >= min(STALL_PROGRESS_M, STALL_FRACTION * abs(v) * STALL_TIME_S):
            if open_stall is not None:
                close(t)
                open_stall = None
            anchor = (t, p, forward_axis(q), anchor[3])
        elif open_stall is None and t - anchor[0] > STALL_TIME_S:
            open_stall = {'t': float(anchor[0]), 'commanded_mps': v}
    if open_stall is not None:
        close(odom[-1][0])
    return out


def compute(odom, claws, status, diag, t0: float = 0.0) -> dict:
    """Every metric of the module docstring; event times relative to ``t0``."""
    fall_list = falls(odom)
    stall_list = stalls(odom, status, diag)
    slip_counts = slips(claws)
    rel = lambda v: round(v - t0, 3)  # noqa: E731
    out = {
        'falls': len(fall_list),
        'fall_events': [{'t': rel(f['t']), 'from_m': round(f['from_m'], 4), 'to_m': round(f['to_m'], 4)}
                        for f in fall_list],
        'min_gripping_claws': min_gripping_claws(claws, status),
        'slips': sum(slip_counts.values()),
        'slips_per_claw': slip_counts,
        'stalls_unreported': sum(1 for s in stall_list if not s['reported']),
        'stall_events': [{'t': rel(s['t']), 'end_t': rel(s['end_t']), 'reported': s['reported'],
                          'commanded_mps': s['commanded_mps']} for s in stall_list],
        'height_gain_m': float(odom[-1][3] - odom[0][3]) if len(odom) >= 2 else None,
    }
    out.update(speeds(odom, status))
    return out


def inspection_heights(odom, samples) -> list:
    """Each inspection's tagged height against the true height gain at its stamp:
    [{'stamp', 'height_m', 'true_height_m', 'tolerance_m', 'ok'}] (samples without a numeric stamp and
    height, or outside the odometry's time span, are left out)."""
    if len(odom) < 2:
        return []
    t = np.array([r[0] for r in odom], float)
    z = np.array([r[3] for r in odom], float)
    out = []
    for smp in samples:
        stamp, h = smp.get('stamp'), smp.get('height_m')
        if not (isinstance(stamp, (int, float)) and isinstance(h, (int, float)) and not isinstance(h, bool)
                and math.isfinite(stamp) and math.isfinite(h)) or not t[0] <= stamp <= t[-1]:
            continue
        true = float(np.interp(stamp, t, z) - z[0])
        tol = INSPECTION_TOL_M + INSPECTION_TOL_FRACTION * abs(true)
        out.append({'stamp': float(stamp), 'height_m': round(float(h), 4), 'true_height_m': round(true, 4),
                    'tolerance_m': round(tol, 4), 'ok': bool(abs(h - true) <= tol)})
    return out


def mission_verdict(steps_ok, falls_n, inspections=None, checked: bool = True):
    """(mission_ok, reasons): the steps' verdict and the ground truth's (module docstring).

    ``steps_ok`` None (no mission) gives None; ``falls_n`` the number of falls (None: unknown);
    ``inspections`` the rows of :func:`inspection_heights` (None: not checked)."""
    if steps_ok is None:
        return None, []
    reasons = [] if steps_ok else ['a mission step failed (mission_steps)']
    if checked:
        if falls_n:
            reasons.append(f'the robot fell {falls_n} time(s) (ground truth, fall_events)')
        for r in inspections or ():
            if not r['ok']:
                reasons.append(f'inspection at t={r["stamp"]:.2f} s tagged {r["height_m"]:.3f} m while the robot '
                               f'was at {r["true_height_m"]:.3f} m (tolerance {r["tolerance_m"]:.3f} m)')
    return not reasons, reasons
