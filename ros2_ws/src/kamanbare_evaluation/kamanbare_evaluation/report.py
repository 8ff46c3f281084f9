"""The run report from a recorded bag: ``summary.json`` and PNG plots (works on any old bag too).

Read with the project's own bag reader (:class:`kamanbare_bag.bagformat.BagReader`) and
rclpy's CDR deserializer. Every time axis is sim time from the messages' own stamps (header.stamp,
or the ``stamp`` field of the JSON status), starting at the first robot message.

Plots (each only when its topics are in the bag):

* ``cpg_output.png``: H1..H4 from ``cpg/output`` (like the paper's Fig. 22);
* ``gait.png``: per leg, the stance phases as bars over time (like the paper's Fig. 12) from the
  commanded claws (``joint_references``: a closed claw reference = stance), with the sim's claw
  grips on bark (``ground_truth/claws``, state 1) overlaid when there were any;
* ``joint_tracking.png``: per leg, hip (jk1) and elevation (jk2) reference against measurement
  (``joint_references`` vs ``joint_states``), with the RMS error of every joint in the summary;
* ``height.png``: the body's height above its start from ``ground_truth/odom``, the distance along
  the start heading, and Mission Control's own height estimate (``mission/status``).

The CPG outputs are also written as numbers, ``cpg_output.csv`` (t, H1..H4).

Usage: ``python -m kamanbare_evaluation.report BAG [--out DIR]`` (the runner's ``--report-only BAG``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys

from .metrics import BODY_LENGTH_M, inspection_heights, mission_verdict
from .metrics import compute as job_metrics

LEGS = ('LEG1', 'LEG2', 'LEG3', 'LEG4')
CLAWS = ('claw1', 'claw2', 'claw3', 'claw4')
STANCE_CLAW_MAX = 0.05        # a claw reference at or below this [rad] is closed: the foot is in stance


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _finite(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if hasattr(x, 'item') and not isinstance(x, (str, bytes)):   # numpy scalars
        return _finite(x.item())
    return x


def _yaw(q) -> float:
    return math.atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] * q[1] + q[2] * q[2]))


def find_namespace(topics) -> str:
    for suffix in ('/cpg/output', '/joint_states', '/ground_truth/odom'):
        for name in topics:
            if name.endswith(suffix):
                return name[:-len(suffix)] or ''
    return '/kamanbare'


_JOINT_KINDS = ('cpg/output', 'joint_references', 'joint_states', 'ground_truth/claws')


def _malformed(kind: str, m, names: dict) -> str | None:
    """Why a decoded message cannot be used by the report (None: it can).

    ``cpg/output`` is a kamanbare_interfaces/CpgState and ``ground_truth/claws`` a ClawStates; bags
    recorded before these types have sensor_msgs/JointState there (position = H, or the claw state),
    read the same way."""
    if kind == 'cpg/output' and hasattr(m, 'output'):
        if not all(math.isfinite(v) for v in m.output):
            return 'a CPG output is not finite'
        return f'{len(m.output)} CPG outputs (at least 4)' if len(m.output) < 4 else None
    if kind == 'ground_truth/claws' and hasattr(m, 'claws'):
        return None if all(c.name for c in m.claws) else 'a claw without a name'
    if kind in _JOINT_KINDS:
        pos = list(m.position)
        if kind != 'cpg/output' and len(m.name) != len(pos):
            return f'{len(m.name)} names but {len(pos)} positions'
        if not all(math.isfinite(v) for v in pos):
            return 'a position is not finite'
        first = names.get(kind)
        if first is not None and kind != 'cpg/output' and not set(first) <= set(m.name):
            missing = sorted(set(first) - set(m.name))
            return f'joint(s) {", ".join(missing[:4])} missing (present in the first message)'
        if kind == 'cpg/output' and len(pos) < 4:
            return f'{len(pos)} CPG outputs (at least 4)'
    elif kind == 'ground_truth/odom':
        p, q = m.pose.pose.position, m.pose.pose.orientation
        if not all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w)):
            return 'a pose value is not finite'
    return None


class BagData:
    """The topics the report needs, decoded into plain lists; malformed messages are skipped and counted."""

    def __init__(self, bag_dir, namespace: str | None = None):
        from rclpy.serialization import deserialize_message

        from kamanbare_bag.bagformat import BagReader
        from kamanbare_bag.record import import_type
        from kamanbare_mission.mission_bridge import sample_dict
        from kamanbare_mission.status_msg import to_dict as status_to_dict
        self.reader = BagReader(str(bag_dir), partial=True)      # a recording cut off by a crash: what it has
        topics = self.reader.topics
        self.counts = {name: t['count'] for name, t in topics.items()}
        self.types = {name: t['type'] for name, t in topics.items()}
        ns = namespace or find_namespace(topics)
        self.ns = ns
        want = {f'{ns}/{n}': n for n in ('cpg/output', 'joint_references', 'joint_states', 'ground_truth/odom',
                                          'ground_truth/claws', 'battery', 'mission/status', 'inspection/sample',
                                          'mission/inspection')}
        want['/diagnostics'] = 'diagnostics'
        present = {k: v for k, v in want.items() if k in topics}
        classes = {k: import_type(topics[k]['type']) for k in present}
        self.cpg, self.refs, self.js, self.odom, self.claws, self.battery = [], [], [], [], [], []
        self.status, self.samples, self.diag = [], [], []
        self.names = {}
        self.malformed: dict[str, int] = {}      # topic -> messages skipped (undecodable or inconsistent)
        self.malformed_example: str | None = None
        for topic, data, log_time, _pub in self.reader.messages(set(present)):
            kind = present[topic]
            try:
                m = deserialize_message(data, classes[topic])
                why = _malformed(kind, m, self.names)
            except Exception as e:  # noqa: BLE001 - any decoding failure is a malformed message, not a crash
                why = f'does not decode ({type(e).__name__})'
            if why:
                self.malformed[topic] = self.malformed.get(topic, 0) + 1
                if self.malformed_example is None:
                    self.malformed_example = f'{topic} at log time {log_time} ns: {why}'
                continue
            if kind == 'cpg/output':
                self.cpg.append((_t(m.header.stamp), list(m.output if hasattr(m, 'output') else m.position)))
            elif kind in ('joint_references', 'joint_states'):
                self.names.setdefault(kind, list(m.name))
                (self.refs if kind == 'joint_references' else self.js).append(
                    (_t(m.header.stamp), dict(zip(m.name, m.position))))
            elif kind == 'ground_truth/odom':
                p, q = m.pose.pose.position, m.pose.pose.orientation
                self.odom.append((_t(m.header.stamp), p.x, p.y, p.z, (q.x, q.y, q.z, q.w)))
            elif kind == 'ground_truth/claws':
                self.claws.append((_t(m.header.stamp), {c.name: float(c.grip) for c in m.claws} if hasattr(m, 'claws')
                                   else dict(zip(m.name, m.position))))
            elif kind == 'battery':
                self.battery.append((_t(m.header.stamp), float(m.voltage), float(m.percentage)))
            elif kind == 'mission/status':
                if hasattr(m, 'state'):         # kamanbare_interfaces/MissionStatus
                    self.status.append(status_to_dict(m))
                    continue
                try:                            # std_msgs/String JSON: bags recorded before MissionStatus
                    self.status.append(json.loads(m.data))
                except ValueError:
                    pass
            elif kind == 'inspection/sample':
                if hasattr(m, 'seq'):           # kamanbare_interfaces/InspectionSample
                    self.samples.append(sample_dict(m))
                    continue
                try:                            # std_msgs/String JSON: bags recorded before InspectionSample
                    self.samples.append(json.loads(m.data))
                except ValueError:
                    pass
            elif kind == 'diagnostics':
                t = _t(m.header.stamp)
                for s in m.status:
                    self.diag.append((t, s.name, s.level[0] if isinstance(s.level, bytes) else int(s.level),
                                      s.message))
        for lst in (self.cpg, self.refs, self.js, self.odom, self.claws, self.battery):
            lst.sort(key=lambda r: r[0])
        stamps = [lst[0][0] for lst in (self.cpg, self.js, self.odom) if lst]
        self.t0 = min(stamps) if stamps else 0.0


# ---- figures -------------------------------------------------------------------------------

def distances(d: BagData) -> dict:
    if len(d.odom) < 2:
        return {}
    import numpy as np
    xyz = np.array([r[1:4] for r in d.odom])
    t = np.array([r[0] for r in d.odom])
    yaw0 = _yaw(d.odom[0][4])
    delta = xyz[-1] - xyz[0]
    along = float(delta[0] * math.cos(yaw0) + delta[1] * math.sin(yaw0))
    across = float(-delta[0] * math.sin(yaw0) + delta[1] * math.cos(yaw0))
    path = float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1)))
    span = float(t[-1] - t[0])
    rise = xyz[:, 2] - xyz[0, 2]
    return {
        'sim_time_s': span,
        'path_length_m': path,
        'net_displacement_m': float(np.linalg.norm(delta)),
        'forward_m': along, 'sideways_m': across,
        'height_start_m': float(xyz[0, 2]), 'height_end_m': float(xyz[-1, 2]),
        'height_gain_m': float(rise[-1]), 'height_max_gain_m': float(rise.max()),
        'speeds': {
            'mean_forward_mps': along / span if span > 0 else None,
            'mean_path_mps': path / span if span > 0 else None,
            'mean_climb_mps': float(rise[-1]) / span if span > 0 else None,
            'forward_body_lengths_per_s': along / span / BODY_LENGTH_M if span > 0 else None,
        },
    }


def tracking(d: BagData) -> dict:
    if not d.refs or not d.js:
        return {}
    import numpy as np
    tr = np.array([r[0] for r in d.refs])
    tj = np.array([r[0] for r in d.js])
    out = {}
    for name in d.names.get('joint_references', []):
        if name not in d.js[0][1]:
            continue
        ref = np.interp(tj, tr, [r[1][name] for r in d.refs])
        meas = np.array([r[1].get(name, np.nan) for r in d.js])
        err = meas - ref
        err = err[np.isfinite(err)]
        if err.size:
            out[name] = {'rms_rad': float(np.sqrt(np.mean(err ** 2))), 'max_abs_rad': float(np.max(np.abs(err)))}
    return out


def stance_intervals(t, stance) -> list:
    """[(start, end)] of the True runs of ``stance`` sampled at ``t``."""
    spans, start = [], None
    for ti, s in zip(t, stance):
        if s and start is None:
            start = ti
        elif not s and start is not None:
            spans.append((start, ti))
            start = None
    if start is not None and len(t):
        spans.append((start, t[-1]))
    return spans


def gait_stance(d: BagData, source: str = 'commanded'):
    """({leg: [(start, end), ...]} in seconds from t0, {leg: duty factor}) of the stance phases, from
    the commanded claws (``joint_references``: a closed claw reference = stance) or from the sim's
    claw grips (``ground_truth/claws`` state 1, only where there is bark to grip)."""
    if source == 'grips':
        series, test = d.claws, (lambda v: v == 1.0)
    else:
        series, test = d.refs, (lambda v: v <= STANCE_CLAW_MAX)
    if not series:
        return {}, {}
    t = [r[0] - d.t0 for r in series]
    spans, duty = {}, {}
    for leg, claw in zip(LEGS, CLAWS):
        st = [test(r[1].get(claw, math.nan)) for r in series]
        spans[leg] = stance_intervals(t, st)
        duty[leg] = sum(st) / len(st) if st else None
    return spans, duty


def gripped(d: BagData) -> bool:
    return any(v == 1.0 for _, c in d.claws for v in c.values())


def faults(d: BagData) -> list:
    """WARN/ERROR/STALE /diagnostics entries grouped by (name, level, message)."""
    groups = {}
    for t, name, level, message in d.diag:
        if level == 0:
            continue
        key = (name, level, message)
        g = groups.setdefault(key, {'name': name, 'level': {1: 'WARN', 2: 'ERROR', 3: 'STALE'}.get(level, str(level)),
                                    'message': message, 'first_t': round(t - d.t0, 3), 'count': 0})
        g['count'] += 1
        g['last_t'] = round(t - d.t0, 3)
    return sorted(groups.values(), key=lambda g: g['first_t'])


def inspection_table(d: BagData) -> list:
    keys = ('seq', 'stamp', 'trigger', 'height_m', 'temperature_c', 'relative_humidity', 'illuminance_lux', 'faults')
    rows = []
    for s in d.samples:
        row = {k: s.get(k) for k in keys}
        if isinstance(row['stamp'], (int, float)):
            row['t'] = round(row['stamp'] - d.t0, 3)
        rows.append(row)
    return rows


def mission_states(d: BagData) -> list:
    changes, last = [], None
    for s in d.status:
        key = (s.get('state'), s.get('reason'))
        if key != last:
            changes.append({'t': round(float(s.get('stamp') or 0) - d.t0, 3), 'state': key[0], 'reason': key[1],
                            'height_m': s.get('height_m')})
            last = key
    return changes


GAP_S = 0.5     # s of sim time without ground_truth/odom (50 Hz): data lost in the recording


def data_gaps(odom) -> list:
    """Intervals of sim time longer than GAP_S with no ground-truth sample recorded (a recorder
    restarted after a crash loses the time from its last flush to the restart): [{'from_s', 'to_s'}]."""
    t = [r[0] for r in odom]
    return [{'from_s': round(a, 3), 'to_s': round(b, 3)} for a, b in zip(t, t[1:]) if b - a > GAP_S]


def summarize(d: BagData) -> dict:
    summary = {'namespace': d.ns, 'topics': dict(sorted(d.counts.items())),
               'message_count': sum(d.counts.values()),
               'bag_partial': list(getattr(getattr(d, 'reader', None), 'partial', [])),
               'data_gaps': data_gaps(d.odom)}
    summary.update(distances(d))
    if d.status:
        est = [float(s.get('height_m') or 0.0) for s in d.status]
        summary['estimated_height'] = {'method': 'Mission Control gait odometry', 'max_m': max(est), 'end_m': est[-1]}
        if 'height_gain_m' in summary:     # the robot's own estimate against ground truth
            summary['estimated_height']['true_height_gain_m'] = summary['height_gain_m']
            summary['estimated_height']['true_forward_m'] = summary['forward_m']
        summary['mission_states'] = mission_states(d)
        summary['final_state'] = d.status[-1].get('state')
    if d.battery:
        v = [b[1] for b in d.battery]
        summary['battery'] = {'start_v': v[0], 'end_v': v[-1], 'min_v': min(v),
                              'start_fraction': d.battery[0][2], 'end_fraction': d.battery[-1][2]}
    summary['inspections'] = inspection_table(d)
    summary['faults'] = faults(d)
    summary['joint_tracking'] = tracking(d)
    _spans, duty = gait_stance(d)
    if duty:
        summary['gait'] = {'source': 'commanded claws (joint_references)', 'duty_factor': duty}
        if gripped(d):
            summary['gait']['grip_fraction'] = gait_stance(d, 'grips')[1]
    if len(d.cpg) > 50:
        try:
            import numpy as np

            from kamanbare_general_control.analysis import analyse
            t = np.array([r[0] for r in d.cpg])
            h = np.array([r[1] for r in d.cpg])
            res = analyse(t - t[0], h)
            summary['cpg'] = {'period_s': res.period, 'cycles': res.cycles, 'oscillating': res.oscillating,
                              'amplitude': list(res.amplitude), 'phase_lags': list(res.phase_lags)}
        except Exception as e:  # noqa: BLE001 - too few cycles (a short run): the figure says why
            summary['cpg'] = {'analysis': f'not available: {e}'}
    # falls, grips, slips, unreported stalls, climb speeds: kamanbare_evaluation.metrics
    summary.update(job_metrics(d.odom, d.claws, d.status, d.diag, t0=d.t0))
    if d.claws:
        summary['claw_states_end'] = {k: {0.0: 'free', 1.0: 'gripping', 2.0: 'slipped'}.get(v, v)
                                      for k, v in d.claws[-1][1].items()}
    return _finite(summary)


# ---- plots ---------------------------------------------------------------------------------

def plot_all(d: BagData, out: pathlib.Path) -> list:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    written = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        written.append(name)

    if d.cpg:
        t = np.array([r[0] for r in d.cpg]) - d.t0
        h = np.array([r[1][:4] for r in d.cpg])
        long_run = t[-1] - t[0] > 30.0
        fig, axes = plt.subplots(2 if long_run else 1, 1, figsize=(10, 6.5 if long_run else 4), squeeze=False)
        windows = [(t[0], t[-1])]
        if long_run:        # and a Fig. 22-sized window from where the outputs start to move
            moving = np.nonzero(np.any(np.abs(np.diff(h, axis=0)) > 1e-3, axis=1))[0]
            start = t[moving[0]] if moving.size else t[0]
            windows.append((start, start + 15.0))
        for ax, (a, b) in zip(axes[:, 0], windows):
            sel = (t >= a) & (t <= b)
            for k in (0, 3, 1, 2):
                ax.plot(t[sel], h[sel, k], label=f'H{k + 1} ({LEGS[k]})', lw=1)
            ax.set(xlabel='sim time [s]', ylabel='H')
            ax.grid(alpha=0.3)
            ax.legend(ncol=4, fontsize=8)
        axes[0, 0].set_title('CPG outputs (cpg/output), cf. the paper\'s Fig. 22'
                             + ('; below: 15 s from the first motion' if long_run else ''))
        save(fig, 'cpg_output.png')

    spans, duty = gait_stance(d)
    if spans:
        grips = gait_stance(d, 'grips')[0] if gripped(d) else {}
        fig, ax = plt.subplots(figsize=(10, 3))
        for i, leg in enumerate(LEGS):
            y = len(LEGS) - i
            ax.broken_barh([(a, b - a) for a, b in spans[leg]], (y - 0.4, 0.8), color='0.25',
                           label='stance (commanded claw closed)' if i == 0 else None)
            if grips:
                ax.broken_barh([(a, b - a) for a, b in grips[leg]], (y - 0.15, 0.3), color='tab:orange',
                               label='claw gripping bark (sim)' if i == 0 else None)
        ax.set_yticks([len(LEGS) - i for i in range(len(LEGS))],
                      [f'{leg} ({duty[leg]:.2f})' if duty[leg] is not None else leg for leg in LEGS])
        ax.set(xlabel='sim time [s]', title='Gait diagram: stance phases per leg (duty factor), cf. Fig. 12')
        ax.set_ylim(0.4, len(LEGS) + 0.6)
        ax.grid(axis='x', alpha=0.3)
        ax.legend(fontsize=7, loc='upper right')
        save(fig, 'gait.png')

    if d.refs and d.js:
        tr = np.array([r[0] for r in d.refs]) - d.t0
        tj = np.array([r[0] for r in d.js]) - d.t0
        fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
        for k, ax in enumerate(axes):
            for j, style in ((1, '-'), (2, '-')):
                name = f'j{k + 1}{j}'
                if name not in d.js[0][1]:
                    continue
                line, = ax.plot(tr, [r[1].get(name, np.nan) for r in d.refs], '--', lw=1, label=f'{name} ref')
                ax.plot(tj, [r[1].get(name, np.nan) for r in d.js], style, lw=1, color=line.get_color(),
                        alpha=0.7, label=f'{name} measured')
            ax.set_ylabel(f'{LEGS[k]} [rad]')
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, ncol=4, loc='upper right')
        axes[0].set_title('Joint tracking: joint_references (dashed) vs joint_states (solid); hip jk1, elevation jk2')
        axes[-1].set_xlabel('sim time [s]')
        save(fig, 'joint_tracking.png')

    if d.odom or d.status:
        fig, ax = plt.subplots(figsize=(10, 4))
        if d.odom:
            t = np.array([r[0] for r in d.odom]) - d.t0
            xyz = np.array([r[1:4] for r in d.odom])
            yaw0 = _yaw(d.odom[0][4])
            along = (xyz[:, 0] - xyz[0, 0]) * math.cos(yaw0) + (xyz[:, 1] - xyz[0, 1]) * math.sin(yaw0)
            ax.plot(t, xyz[:, 2] - xyz[0, 2], label='height above start (ground truth z)')
            ax.plot(t, along, label='distance along start heading (ground truth)', alpha=0.7)
        if d.status:
            ax.plot([float(s.get('stamp') or 0) - d.t0 for s in d.status],
                    [float(s.get('height_m') or 0) for s in d.status], '.-', ms=3,
                    label="Mission Control's height estimate (gait odometry)")
        ax.set(xlabel='sim time [s]', ylabel='[m]', title='Height against time')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, 'height.png')
    return written


def make_report(bag_dir, out_dir, extra: dict | None = None, namespace: str | None = None, log=print) -> dict:
    """Read the bag, write summary.json and the plots into ``out_dir``; return the summary."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = BagData(bag_dir, namespace)
    for line in d.reader.partial:
        log(f'warning: {line} (the recording was cut off there)')
    if d.malformed:
        log(f'warning: skipped {sum(d.malformed.values())} malformed message(s) on '
            f'{", ".join(sorted(d.malformed))}; first: {d.malformed_example}')
    return write_report(d, out, extra, bag=os.path.abspath(str(bag_dir)), log=log)


def apply_mission_truth(summary: dict, d) -> None:
    """``mission_ok`` = the mission steps' verdict and the ground truth's (kamanbare_evaluation.metrics,
    "Mission truth"); the steps' own verdict stays in ``mission_steps_ok``, the reasons of a failure in
    ``mission_failed_because``."""
    steps_ok = summary.get('mission_steps_ok', summary.get('mission_ok'))
    summary['mission_steps_ok'] = steps_ok
    checked = len(d.odom) >= 2
    world = (summary.get('arguments') or {}).get('world')
    heights = world != 'flat' if world else gripped(d)
    rows = inspection_heights(d.odom, d.samples) if checked and heights else None
    ok, reasons = mission_verdict(steps_ok, summary.get('falls') if checked else None, rows, checked=checked)
    summary['mission_ok'] = ok
    summary['mission_failed_because'] = reasons
    summary['mission_truth'] = {
        'checked': checked, 'falls': summary.get('falls') if checked else None,
        'inspection_heights': rows if rows is not None else (
            'not checked: no ground truth' if not checked else
            'not checked: on flat ground the height is the distance walked')}


def write_report(d, out: pathlib.Path, extra: dict | None = None, bag: str | None = None, log=print) -> dict:
    """summary.json, the plots and cpg_output.csv of ``d``: a :class:`BagData`, or anything with the
    same series (the offline run's recording, :class:`kamanbare_evaluation.offline.Recording`)."""
    previous = {}
    if extra is None and (out / 'summary.json').is_file():
        # a report rebuilt in place keeps what only the run knew (mission steps, processes, ...)
        try:
            previous = json.loads((out / 'summary.json').read_text())
        except ValueError:
            previous = {}
    summary = {**previous, 'bag': bag, **(extra or {}), **summarize(d)}
    apply_mission_truth(summary, d)
    summary['plots'] = plot_all(d, out)
    if d.cpg:                                   # the CPG outputs as numbers too (t from the first robot message)
        with open(out / 'cpg_output.csv', 'w') as fh:
            fh.write('t,H1,H2,H3,H4\n')
            for t, h in d.cpg:
                fh.write(f'{t - d.t0:.4f},' + ','.join(f'{x:.6f}' for x in h[:4]) + '\n')
    with open(out / 'summary.json', 'w') as fh:
        json.dump(_finite(summary), fh, indent=1, allow_nan=False)
    try:
        log(format_summary(summary))
    except BrokenPipeError:
        pass
    return summary


def format_summary(s: dict) -> str:
    lines = []
    if 'sim_time_s' in s:
        sp = s.get('speeds', {})
        lines.append(f'{s["sim_time_s"]:.1f} s of sim time: forward {s["forward_m"]:+.3f} m, sideways '
                     f'{s["sideways_m"]:+.3f} m, path {s["path_length_m"]:.3f} m, '
                     f'height gain {s["height_gain_m"]:+.3f} m '
                     f'(max {s["height_max_gain_m"]:+.3f} m); mean forward speed '
                     + (f'{sp["mean_forward_mps"]:.4f} m/s ({sp["forward_body_lengths_per_s"]:.3f} body lengths/s)'
                        if sp.get('mean_forward_mps') is not None else 'n/a'))
    if 'estimated_height' in s:
        e = s['estimated_height']
        truth = (f' (ground truth: height gain {e["true_height_gain_m"]:+.3f} m, forward {e["true_forward_m"]:+.3f} m)'
                 if 'true_height_gain_m' in e else '')
        lines.append(f'estimated height (gait odometry): max {e["max_m"]:.3f} m, end {e["end_m"]:.3f} m{truth}; '
                     f'final state {s.get("final_state")}')
    if s.get('mission_ok') is not None:
        lines.append('mission ' + ('ok' if s['mission_ok'] else 'FAILED: ' + '; '.join(s.get('mission_failed_because')
                                                                                  or ['(no reason recorded)'])))
    if 'falls' in s:
        def speed(key):
            return 'n/a' if s.get(key) is None else f'{s[key]:.4f} m/s'
        bl = s.get('body_lengths_per_s')
        lines.append(f'falls {s["falls"]}, fewest claws gripping on bark {s.get("min_gripping_claws")}, slips '
                     f'{s.get("slips")}, unreported stalls {s.get("stalls_unreported")}; climb '
                     f'{speed("climb_speed_mps")} ({"n/a" if bl is None else f"{bl:.3f}"} body lengths/s), '
                     f'descent {speed("descent_speed_mps")}')
    if 'battery' in s:
        b = s['battery']
        lines.append(f'battery {b["start_v"]:.2f} V -> {b["end_v"]:.2f} V')
    if s.get('inspections'):
        lines.append('inspections:  t [s]  trigger   height [m]  temp [C]  RH      lux')
        for r in s['inspections']:
            def f(v, fmt):
                return format(v, fmt) if isinstance(v, (int, float)) else '   -   '
            lines.append(f'  {f(r.get("t"), "7.2f")}  {str(r.get("trigger")):<8}  {f(r.get("height_m"), "8.3f")}  '
                         f'{f(r.get("temperature_c"), "7.2f")}  {f(r.get("relative_humidity"), "5.3f")}  '
                         f'{f(r.get("illuminance_lux"), "8.0f")}')
    if s.get('faults'):
        lines.append(f'{len(s["faults"])} kinds of WARN/ERROR diagnostics, e.g. '
                     + '; '.join(f'{g["level"]} {g["name"]}: {g["message"]} (x{g["count"]})' for g in s['faults'][:3]))
    return '\n'.join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description='Summary and plots of a Kamanbare bag')
    ap.add_argument('bag')
    ap.add_argument('--out', help='folder for summary.json and the plots (default: the bag\'s parent folder)')
    ap.add_argument('--namespace')
    args = ap.parse_args(argv)
    out = args.out or str(pathlib.Path(args.bag).resolve().parent)
    from kamanbare_bag.bagformat import BagError
    try:
        make_report(args.bag, out, namespace=args.namespace)
    except BagError as e:
        print(f'report: error: {e}', file=sys.stderr)
        return 2
    print(f'wrote {out}/summary.json and plots')
    return 0


if __name__ == '__main__':
    sys.exit(main())
