"""The report reads Mission Control's status, the CPG outputs, the sim's claw states and the inspection
samples from a bag whatever the bag's age: the typed messages (MissionStatus, CpgState, ClawStates,
InspectionSample) and, from bags recorded before them, std_msgs/String JSON and sensor_msgs/JointState."""

import json
import math

from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from kamanbare_bag import bagformat as bf
from kamanbare_evaluation.report import BagData
from kamanbare_interfaces.msg import ClawState, ClawStates, CpgState
from kamanbare_mission import status_msg
from kamanbare_mission.mission_actions import sample_message

NS = '/kamanbare'


def stamp(t):
    return Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))


def write(path, typed: bool):
    defs = bf.MsgDefinitions()
    w = bf.BagWriter(str(path))
    kinds = ({'cpg/output': 'kamanbare_interfaces/msg/CpgState',
              'ground_truth/claws': 'kamanbare_interfaces/msg/ClawStates',
              'mission/status': 'kamanbare_interfaces/msg/MissionStatus',
              'inspection/sample': 'kamanbare_interfaces/msg/InspectionSample'} if typed else
             {'cpg/output': 'sensor_msgs/msg/JointState', 'ground_truth/claws': 'sensor_msgs/msg/JointState',
              'mission/status': 'std_msgs/msg/String', 'inspection/sample': 'std_msgs/msg/String'})
    ids = {k: w.add_topic(f'{NS}/{k}', t, defs.full_text(t), [bf.qos_profile(depth=10)]) for k, t in kinds.items()}
    for i in range(10):
        t = 1.0 + 0.1 * i
        grips = [ClawState.GRIPPING, ClawState.GRIPPING, ClawState.FREE if i < 5 else ClawState.SLIPPED,
                 ClawState.GRIPPING]
        status = {'state': 'climbing', 'reason': 'climb_to 0.3 m', 'height_m': 0.01 * i, 'height_valid': True,
                  'stamp': t, 'history': []}
        if typed:
            cpg = CpgState(gait='walk', running=True, leg=['LEG1', 'LEG2', 'LEG3', 'LEG4'],
                           output=[0.1 * i, -0.1, 0.2, -0.2])
            claws = ClawStates(claws=[ClawState(name=f'claw{k + 1}', grip=g, angle=0.1, closed=True)
                                      for k, g in enumerate(grips)])
            st = status_msg.to_msg(status, [], stamp(t))
        else:
            cpg = JointState(name=['LEG1', 'LEG2', 'LEG3', 'LEG4'], position=[0.1 * i, -0.1, 0.2, -0.2])
            claws = JointState(name=[f'claw{k + 1}' for k in range(4)], position=[float(g) for g in grips],
                               effort=[0.1] * 4)
            st = String(data=json.dumps(status))
        cpg.header.stamp = claws.header.stamp = stamp(t)
        ns = int(t * 1e9)
        w.write(ids['cpg/output'], serialize_message(cpg), ns)
        w.write(ids['ground_truth/claws'], serialize_message(claws), ns)
        w.write(ids['mission/status'], serialize_message(st), ns)
        if i % 3 == 0:              # environmental_inspection's record (the old bags' JSON)
            faults = {} if i else {'illuminance': 'no reading for 6.0 s'}
            sample = {'seq': i // 3 + 1, 'stamp': t, 'trigger': 'height', 'height_m': 0.01 * i,
                      'height_method': 'gait odometry (mission_control)', 'height_valid': True,
                      'temperature_c': 21.0 + 0.5 * i, 'relative_humidity': 0.6,
                      'illuminance_lux': None if faults else 12000.0, 'faults': faults, 'valid': not faults}
            smp = sample_message(sample) if typed else String(data=json.dumps(sample))
            w.write(ids['inspection/sample'], serialize_message(smp), ns)
    w.close()


def test_typed_and_old_bags_read_alike(tmp_path):
    got = {}
    for typed in (True, False):
        path = tmp_path / ('typed' if typed else 'old')
        write(path, typed)
        d = BagData(path, NS)
        assert not d.malformed, d.malformed_example
        got[typed] = d
    new, old = got[True], got[False]
    assert len(new.cpg) == len(old.cpg) == 10 and new.cpg == old.cpg
    assert math.isclose(new.cpg[-1][1][0], 0.9)
    assert new.claws == old.claws and new.claws[-1][1] == {'claw1': 1.0, 'claw2': 1.0, 'claw3': 2.0, 'claw4': 1.0}
    assert [s['state'] for s in new.status] == [s['state'] for s in old.status] == ['climbing'] * 10
    assert [s['height_m'] for s in new.status] == [s['height_m'] for s in old.status]
    assert len(new.samples) == len(old.samples) == 4
    keys = ('seq', 'trigger', 'height_m', 'temperature_c', 'relative_humidity', 'illuminance_lux',
            'faults', 'valid')
    assert [{k: s[k] for k in keys} for s in new.samples] == [{k: s[k] for k in keys} for s in old.samples]
    assert all(math.isclose(a['stamp'], b['stamp'], abs_tol=1e-9) for a, b in zip(new.samples, old.samples))
    assert new.samples[0]['illuminance_lux'] is None and new.samples[0]['faults'] == {
        'illuminance': 'no reading for 6.0 s'}
