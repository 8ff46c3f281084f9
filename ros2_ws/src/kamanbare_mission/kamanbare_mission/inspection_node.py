"""Environmental Inspection node: checked sensor samples tagged with the estimated height.

Thin glue over :mod:`kamanbare_mission.sensor_check`. The height comes from Mission Control's
gait odometry (``mission/height``), the robot's single height estimate, so that samples and
missions never disagree on it; topics and parameters are listed in this package's README.md.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from sensor_msgs.msg import Illuminance, RelativeHumidity, Temperature

from kamanbare_common.diagnostics import array, status
from kamanbare_common.node import run_node
from kamanbare_common.params import declare
from kamanbare_common.qos import SENSOR_DATA
from kamanbare_common.stamps import now_sec as seconds
from kamanbare_common.stamps import to_msg
from kamanbare_general_control.input_guard import guard_node
from kamanbare_interfaces.msg import InspectionSample
from kamanbare_interfaces.srv import TakeSample

from .mission_actions import sample_message
from .sensor_check import OK, WARN, SamplingSchedule, SensorChecker

# name, message type, field, unit, physical range defaults (typical digital sensor ranges)
SENSORS = (
    ('temperature', Temperature, 'temperature', 'degC', -40.0, 85.0),
    ('humidity', RelativeHumidity, 'relative_humidity', 'fraction', 0.0, 1.0),
    ('illuminance', Illuminance, 'illuminance', 'lux', 0.0, 200000.0),
)
JSON_KEYS = {'temperature': 'temperature_c', 'humidity': 'relative_humidity', 'illuminance': 'illuminance_lux'}


def parameters() -> dict:
    """Every parameter of the node: name -> (default, description, lowest, highest); the node declares
    these, and the in-process inspection of ``scripts/run --offline`` takes the same defaults."""
    table = {
        'sample_every_m': (0.1, 'take a sample every this much height change [m] (0 = off)', 0.0, 100.0),
        'sample_period_s': (10.0, 'take a sample every this many seconds (0 = off)', 0.0, 86400.0),
        'silence_timeout_s': (5.0, 'a sensor without a reading this long is silent (ERROR) [s]', 0.1, 3600.0),
        'stuck_timeout_s': (30.0, 'a value unchanged this long is stuck (WARN) [s]', 0.1, 86400.0),
        'stuck_min_readings': (5, 'and over at least this many readings', 2, 100000),
    }
    for name, _, _, unit, lo, hi in SENSORS:
        table[f'{name}_min'] = (lo, f'lowest physically valid {name} [{unit}]', -1e9, 1e9)
        table[f'{name}_max'] = (hi, f'highest physically valid {name} [{unit}]', -1e9, 1e9)
        table[f'{name}_stuck_tolerance'] = (0.0, f'{name} changes up to this count as unchanged [{unit}]', 0.0, 1e6)
    table['height_timeout_s'] = (2.0, 'a height estimate older than this is not valid [s]', 0.1, 3600.0)
    return table


class EnvironmentalInspection(Node):
    def __init__(self):
        super().__init__('environmental_inspection')
        self.guard = guard_node(self)     # a callback error never ends the node; rejections reported
        v = {name: declare(self, name, *spec) for name, spec in parameters().items()}
        self.every_m, self.every_s = v['sample_every_m'], v['sample_period_s']
        self.checkers = {name: SensorChecker(name, unit, v[f'{name}_min'], v[f'{name}_max'], v['silence_timeout_s'],
                                             v['stuck_timeout_s'], v['stuck_min_readings'],
                                             v[f'{name}_stuck_tolerance'])
                         for name, _, _, unit, _lo, _hi in SENSORS}
        self.height_timeout_s = v['height_timeout_s']
        self.height = None                   # (value [m], node time [s]) of the last mission/height
        self.schedule = SamplingSchedule(self.every_m, self.every_s)
        self.raw = {}
        self.count = 0
        self.last_sample = None
        self.pubs = {name: self.create_publisher(mtype, f'inspection/{name}', 10) for name, mtype, *_ in SENSORS}
        self.pub_height = self.create_publisher(PointStamped, 'inspection/height', 10)
        self.pub_sample = self.create_publisher(InspectionSample, 'inspection/sample', 50)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        for name, mtype, *_ in SENSORS:
            self.create_subscription(mtype, f'env/{name}', lambda m, n=name: self._on_sensor(n, m),
                                     SENSOR_DATA)
        self.create_subscription(PointStamped, 'mission/height', self._on_height, 10)
        self.create_service(TakeSample, 'inspection/sample_now', self._on_sample_now)
        self._levels = {}
        self.create_timer(0.1, self._on_tick)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'environmental inspection: every {self.every_m:g} m / {self.every_s:g} s')

    def _on_sensor(self, name, msg):
        field = next(s[2] for s in SENSORS if s[0] == name)
        verdict = self.checkers[name].feed(getattr(msg, field), seconds(self))
        self.raw[name] = msg
        if self._levels.get(name, OK) != verdict.level:
            self._levels[name] = verdict.level
            if not verdict.ok:
                self.get_logger().warning(verdict.reason)
            self._publish_diagnostics()

    def _on_height(self, msg):
        # NaN is Mission Control's marker of an invalid estimate (after a fall): no height from then on
        z = float(msg.point.z)
        self.height = (z if math.isfinite(z) else None, seconds(self))

    def current_height(self, now):
        """(height or None, valid): the last estimate, valid while fresher than height_timeout_s;
        (None, False) while Mission Control marks it invalid."""
        if self.height is None or self.height[0] is None:
            return None, False
        return self.height[0], now - self.height[1] <= self.height_timeout_s

    def _on_tick(self):
        now = seconds(self)
        if now == 0.0:
            return              # use_sim_time before the first /clock: silence is counted from the first tick
        for name, c in self.checkers.items():     # silence becomes visible here
            level = c.check(now).level
            if self._levels.get(name, OK) != level:
                self._levels[name] = level
                self._publish_diagnostics()
        height, _ = self.current_height(now)
        trigger = self.schedule.due(now, height)
        if trigger:
            self.take_sample(trigger)

    def take_sample(self, trigger: str) -> dict:
        now = seconds(self)
        height, height_valid = self.current_height(now)
        self.schedule.taken(now, height)
        self.count += 1
        stamp = to_msg(now)                 # one instant for the sample, its sensor messages and its height tag
        if not height_valid:
            height = None                   # a stale or invalid estimate never tags a sample
        record = {'seq': self.count, 'stamp': now, 'trigger': trigger, 'height_m': height,
                  'height_method': 'gait odometry (mission_control)', 'height_valid': height_valid, 'faults': {}}
        for name, mtype, field, *_ in SENSORS:
            c = self.checkers[name]
            verdict = c.check(now)
            value = c.good_value(now)
            record[JSON_KEYS[name]] = value
            if value is None:
                record['faults'][name] = verdict.reason
                continue
            out = mtype()
            out.header.stamp = stamp
            raw = self.raw.get(name)
            out.header.frame_id = raw.header.frame_id if raw is not None and raw.header.frame_id else 'base_link'
            setattr(out, field, float(value))
            out.variance = float(raw.variance) if raw is not None else 0.0
            self.pubs[name].publish(out)
        if height is not None and height_valid:
            hp = PointStamped()
            hp.header.stamp = stamp
            hp.header.frame_id = 'tree'
            hp.point.z = float(height)
            self.pub_height.publish(hp)
        record['valid'] = not record['faults']
        self.last_sample = record
        self.pub_sample.publish(sample_message(record))
        return record

    def _on_sample_now(self, request, response):
        record = self.take_sample('request')
        response.success = any(record[k] is not None for k in JSON_KEYS.values())
        response.sample = sample_message(record)
        if response.success:
            response.message = f'sample {record["seq"]} taken' + ('' if record['valid'] else
                                                                 f' (missing: {", ".join(sorted(record["faults"]))})')
        else:
            response.message = 'no sensor gave a valid value: ' + '; '.join(
                f'{k}: {v}' for k, v in sorted(record['faults'].items()))
        return response

    def _publish_diagnostics(self):
        now = seconds(self)
        statuses = []
        for name, c in self.checkers.items():
            v = c.check(now)
            statuses.append(status(f'environmental_inspection: {name}', v.level, v.reason,
                                   {'value': c.value, 'unit': c.unit, 'readings': c.readings,
                                    'rejected': c.rejected, 'range': f'[{c.min_valid:g}, {c.max_valid:g}]'}))
        height, valid = self.current_height(now)
        invalid = self.height is not None and self.height[0] is None
        message = (f'{height:.3f} m (gait odometry of mission_control)' if valid else
                   'height estimate marked invalid by mission_control (NaN on mission/height)' if invalid else
                   'no height estimate yet (mission/height)' if height is None else
                   f'height estimate stale (last {height:.3f} m)')
        statuses.append(status('environmental_inspection: height', OK if valid else WARN, message,
                               {'height_m': height, 'valid': valid, 'samples': self.count}))
        self.pub_diag.publish(array(self, statuses))


def main(args=None):
    return run_node(EnvironmentalInspection, args, 'environmental_inspection', executor='single')
