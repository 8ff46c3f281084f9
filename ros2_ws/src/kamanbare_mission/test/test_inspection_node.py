"""environmental_inspection as a real process; the test publishes the raw sensors and joint_states."""

import importlib.util
import pathlib

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import Temperature

from kamanbare_interfaces.srv import TakeSample
from kamanbare_mission.mission_bridge import sample_dict
from kamanbare_testing import executable

_spec = importlib.util.spec_from_file_location('robot_stub', pathlib.Path(__file__).with_name('robot_stub.py'))
stub = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stub)


def test_samples_tagged_with_height_and_faults_reported(launch, ros):
    proc = launch(executable('kamanbare_mission', 'environmental_inspection') + [
        '--ros-args', '-p', 'sample_period_s:=1.0', '-p', 'sample_every_m:=0.05', '-p', 'silence_timeout_s:=1.0',
        '-p', 'stuck_timeout_s:=1.0'])
    sensors = stub.Sensors(ros.node)
    height_pub = ros.node.create_publisher(PointStamped, 'mission/height', 10)   # Mission Control's estimate
    climb = {'z': 0.0, 'v': 0.0}

    def publish_height():
        climb['z'] += climb['v'] * 0.05
        msg = PointStamped()
        msg.header.frame_id = 'tree'
        msg.point.z = climb['z']
        height_pub.publish(msg)
    ros.node.create_timer(0.05, publish_height)
    samples = stub.SampleTopic(ros.node)
    temps, diags = [], {}
    ros.node.create_subscription(Temperature, 'inspection/temperature', temps.append, 10)
    tags = {}

    def on_tag(m):
        tags[(m.header.stamp.sec, m.header.stamp.nanosec)] = m.point.z
    ros.node.create_subscription(PointStamped, 'inspection/height', on_tag, 10)

    def on_diag(msg):
        for s in msg.status:
            if s.name.startswith('environmental_inspection'):
                diags[s.name] = (s.level[0], s.message)
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    ros.spin_until(lambda: samples.items and temps, 15, 'a periodic sample')
    first = samples.last
    assert first['valid'] and abs(first['temperature_c'] - 21.0) < 0.5 and 0.5 < first['relative_humidity'] < 0.7
    assert first['illuminance_lux'] > 10000 and first['trigger'] == 'period'
    assert first['height_valid'] and first['height_m'] == 0.0
    # the robot climbs: samples every 5 cm of estimated height, tagged with it
    climb['v'] = 0.1
    ros.spin_until(lambda: samples.last['height_m'] > 0.2, 15, 'height samples')
    heights = [s['height_m'] for s in samples.items if s['trigger'] == 'height']
    assert len(heights) >= 3 and all(b - a >= 0.045 for a, b in zip(heights, heights[1:]))
    ros.spin_until(lambda: (temps[-1].header.stamp.sec, temps[-1].header.stamp.nanosec) in tags, 10,
                   'the height tag of the last sample on inspection/height')
    stamp = (temps[-1].header.stamp.sec, temps[-1].header.stamp.nanosec)      # the height tag shares the stamp
    assert abs(tags[stamp] - samples.last['height_m']) < 1e-9 and tags[stamp] > 0.2
    # sample now (the service)
    client = ros.node.create_client(TakeSample, 'inspection/sample_now')
    res = ros.call(client, TakeSample.Request())
    rec = sample_dict(res.sample)
    assert res.success and rec['trigger'] == 'request' and rec['height_m'] > 0.2
    assert res.message == f'sample {rec["seq"]} taken' and rec['seq'] > first['seq']
    # faults: out of range temperature, stuck humidity, silent illuminance
    n_temps = len(temps)
    sensors.temperature = 150.0
    sensors.humidity_stuck = True
    sensors.illuminance_on = False
    ros.spin_until(lambda: diags.get('environmental_inspection: temperature', (0,))[0] == 2
                   and diags.get('environmental_inspection: humidity', (0,))[0] == 1
                   and diags.get('environmental_inspection: illuminance', (0,))[0] == 2, 10, 'fault diagnostics')
    assert 'out of range' in diags['environmental_inspection: temperature'][1]
    assert 'stuck' in diags['environmental_inspection: humidity'][1]
    assert 'no reading' in diags['environmental_inspection: illuminance'][1]
    res = ros.call(client, TakeSample.Request())
    rec = sample_dict(res.sample)
    assert not res.success and not rec['valid'] and res.message.startswith('no sensor gave a valid value: ')
    assert rec['temperature_c'] is None and rec['relative_humidity'] is None and rec['illuminance_lux'] is None
    assert set(rec['faults']) == {'temperature', 'humidity', 'illuminance'}
    ros.spin_for(0.5)                                     # a while of faulty readings: none may be forwarded
    assert all(abs(t.temperature - 21.0) < 1.0 for t in temps) and len(temps) >= n_temps  # no bad value forwarded
    # recovery
    sensors.temperature = 22.0
    ros.spin_until(lambda: diags.get('environmental_inspection: temperature', (2,))[0] == 0, 10, 'recovery')
    res = ros.call(client, TakeSample.Request())
    rec = sample_dict(res.sample)
    assert res.success and abs(rec['temperature_c'] - 22.0) < 0.5 and 'temperature' not in rec['faults']
    # an estimate marked invalid (NaN on mission/height, mission_control after a fall) never tags a sample
    climb['v'], climb['z'] = 0.0, float('nan')
    ros.spin_until(lambda: 'marked invalid' in diags.get('environmental_inspection: height', (0, ''))[1], 10,
                   'invalid height in diagnostics')
    n_tags = len(tags)
    rec = sample_dict(ros.call(client, TakeSample.Request()).sample)
    assert rec['height_m'] is None and rec['height_valid'] is False and rec['temperature_c'] is not None
    ros.spin_for(0.3)                                     # a while: no height tag may follow
    assert len(tags) == n_tags
    assert proc.stop() == 0
