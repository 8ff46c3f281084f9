"""Mission Control's status: the status dict to kamanbare_interfaces/MissionStatus and back.

Mission Control keeps its status as a dict (:meth:`MissionControl.status_dict`, the state machine's
snapshot plus the joints, legs, odometry and fall detector); ``mission/status`` carries it typed
(:func:`to_msg`). :func:`to_dict` gives the base-station protocol's telemetry object from the message
(Communication converts at the TCP boundary; the report reads bags with it): every field of
``PROTOCOL.md`` but ``last_inspection`` (Communication has the inspection stream), with ``fall``
holding the verdict's ``t``, ``cause`` and ``reason`` and ``fall_detection`` ``enabled`` and
``fallen`` (the detector's live figures are on /diagnostics, ``mission_control: fall detection``).
``height_m`` and the other optional numbers are None where the message has NaN.
"""

from __future__ import annotations

import math

from kamanbare_description.names import LEGS, claw_name, joint_name

REPORT_LEVELS = {'WARN': 1, 'ERROR': 2}


def _f(v) -> float:
    """A float for the message: None (and anything not a number) is NaN."""
    try:
        return float(v) if v is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


def _opt(v: float, digits: int | None = None):
    """None for NaN; float32 fields are rounded to ``digits``."""
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), digits) if digits is not None else float(v)


def to_msg(s: dict, claws: list, stamp):
    """MissionStatus from Mission Control's status dict, its claw states (ClawState list) and the stamp."""
    from diagnostic_msgs.msg import KeyValue

    from kamanbare_interfaces.msg import MissionStatus, MissionTransition
    battery = s.get('battery') or {}
    fall = s.get('fall') if isinstance(s.get('fall'), dict) else None
    report = s.get('last_report') if isinstance(s.get('last_report'), dict) else None
    heard = s.get('heard_age_s') or {}
    joints = s.get('joints') or {}
    odo = s.get('odometry') or {}
    detector = s.get('fall_detection') or {}
    m = MissionStatus(
        stamp=stamp, state=str(s.get('state', '')), reason=str(s.get('reason') or ''),
        target_height=_f(s.get('target_height_m')), height=_f(s.get('height_m')),
        height_valid=bool(s.get('height_valid')), height_invalid_reason=str(s.get('height_invalid_reason') or ''),
        height_last_valid=_f(s.get('height_last_valid_m')), velocity=_f(s.get('velocity_mps')),
        gait=str(s.get('gait') or ''), speed=_f(s.get('speed_mps')), on_surface=bool(s.get('on_surface')),
        battery_status=str(battery.get('status') or MissionStatus.BATTERY_UNKNOWN),
        battery_voltage=_f(battery.get('voltage')), battery_fraction=_f(battery.get('fraction')),
        faults=[KeyValue(key=str(k), value=str(v)) for k, v in (s.get('faults') or {}).items()],
        silent=[str(x) for x in s.get('silent') or ()], claws=list(claws),
        inspections=int(s.get('inspections') or 0),
        fall='' if fall is None else str(fall.get('reason', '')),
        fall_cause='' if fall is None else str(fall.get('cause') or ''),
        fall_time=math.nan if fall is None else _f(fall.get('t')),
        fall_detection=bool(detector.get('enabled', False)), fallen=bool(detector.get('fallen', False)),
        last_report='' if report is None else str(report.get('message', '')),
        last_report_level=0 if report is None else REPORT_LEVELS.get(report.get('level'), 1),
        last_report_time=math.nan if report is None else _f(report.get('t')),
        history=[MissionTransition(t=_f(h.get('t')), from_state=str(h.get('from', '')), to_state=str(h.get('to', '')),
                                   reason=str(h.get('reason') or ''))
                 for h in s.get('history') or () if isinstance(h, dict)],
        monitored=[str(k) for k in heard], heard_age=[_f(v) for v in heard.values()],
        joint_names=[str(k) for k in joints], joint_positions=[_f(v) for v in joints.values()],
        odometry_method=str(odo.get('method') or ''), odometry_height=_f(odo.get('height_m')),
        odometry_distance=_f(odo.get('distance_m')),
        odometry_strides=[max(0, int(n)) for n in odo.get('strides') or ()])
    return m


def legs_object(joints: dict, gripping) -> dict:
    """The telemetry's ``legs`` object from joint positions by name (kamanbare_description.names): per
    leg its hip, elevation, knee and claw angles (None when missing) and ``gripping(claw, angle)``
    (None without a claw angle)."""
    out = {}
    for k, leg in enumerate(LEGS, start=1):
        claw = claw_name(k)
        angle = joints.get(claw)
        out[leg] = {'hip': joints.get(joint_name(k, 1)), 'elevation': joints.get(joint_name(k, 2)),
                    'knee': joints.get(joint_name(k, 3)), 'claw': angle,
                    'gripping': None if angle is None else gripping(claw, angle)}
    return out


def to_dict(m) -> dict:
    """The protocol's telemetry object from a MissionStatus (see the module docstring)."""
    joints = {n: _opt(v) for n, v in zip(m.joint_names, m.joint_positions)}
    closed = {c.name: bool(c.closed) for c in m.claws}
    legs = legs_object(joints, lambda claw, _angle: closed.get(claw))
    fall = None
    if m.fall or m.fall_cause:
        fall = {'t': _opt(m.fall_time), 'cause': m.fall_cause or None, 'reason': m.fall}
    report = None
    if m.last_report_level:
        report = {'t': _opt(m.last_report_time), 'level': 'ERROR' if m.last_report_level >= 2 else 'WARN',
                  'message': m.last_report}
    return {
        'stamp': m.stamp.sec + m.stamp.nanosec * 1e-9, 'state': m.state, 'reason': m.reason,
        'target_height_m': _opt(m.target_height),
        'height_m': _opt(m.height) if m.height_valid else None, 'height_valid': bool(m.height_valid),
        'height_invalid_reason': m.height_invalid_reason or None, 'height_last_valid_m': _opt(m.height_last_valid),
        'fall': fall, 'velocity_mps': _opt(m.velocity), 'gait': m.gait, 'speed_mps': _opt(m.speed),
        'battery': {'status': m.battery_status, 'voltage': _opt(m.battery_voltage, 4),
                    'fraction': _opt(m.battery_fraction, 4)},
        'faults': {kv.key: kv.value for kv in m.faults}, 'silent': list(m.silent), 'last_report': report,
        'heard_age_s': {k: _opt(v) for k, v in zip(m.monitored, m.heard_age)},
        'history': [{'t': _opt(h.t), 'from': h.from_state, 'to': h.to_state, 'reason': h.reason} for h in m.history],
        'on_surface': bool(m.on_surface), 'joints': joints, 'legs': legs,
        'odometry': {'height_m': _opt(m.odometry_height), 'distance_m': _opt(m.odometry_distance),
                     'strides': list(m.odometry_strides), 'method': m.odometry_method},
        'inspections': int(m.inspections),
        'fall_detection': {'enabled': bool(m.fall_detection), 'fallen': bool(m.fallen)},
    }
