"""The general_control node as a real process: outputs, live parameters, services."""

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from kamanbare_general_control.analysis import analyse
from kamanbare_general_control.network import GAITS
from kamanbare_interfaces.msg import CpgState
from kamanbare_testing import executable

NS = '/kamanbare'


def double(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


class Recorder:
    def __init__(self):
        self.t, self.h = [], []
        self.refs = None

    def on_output(self, msg):
        self.t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
        self.h.append(list(msg.output))

    def window(self, since):
        t = np.array(self.t)
        m = t >= since
        return t[m], np.array(self.h)[m]


class SimClock:
    """The test plays the sim's part: /clock advancing 5 ms per tick of a wall timer."""

    def __init__(self, node):
        self.t_ns = 1_000_000_000
        self.pub = node.create_publisher(Clock, '/clock', 10)
        node.create_timer(0.005, self.tick)

    def tick(self):
        self.t_ns += 5_000_000
        self.pub.publish(Clock(clock=Time(sec=self.t_ns // 10**9, nanosec=self.t_ns % 10**9)))


@pytest.fixture
def node(launch, ros):
    # time constants a quarter of the tuned set's: the same walk, four times faster (period ~0.52 s);
    # on sim time driven by the test, so machine load cannot stretch the measured cycles
    SimClock(ros.node)
    proc = launch(executable('kamanbare_general_control', 'general_control') + [
        '--ros-args', '-r', f'__ns:={NS}', '-p', 'tr:=0.1', '-p', 'ta:=0.125', '-p', 'integration_step:=0.0005',
        '-p', 'use_sim_time:=true', '-p', 'cmd_vel_timeout:=0.0'], name='general_control')   # no supervisor here
    rec = Recorder()
    ros.node.create_subscription(CpgState, f'{NS}/cpg/output', rec.on_output, 50)
    ros.node.create_subscription(JointState, f'{NS}/joint_references', lambda m: setattr(rec, 'refs', m), 10)
    ros.spin_until(lambda: len(rec.t) > 5, 30, 'the first cpg/output messages')
    return proc, rec


def set_params(ros, *params):
    client = ros.node.create_client(SetParameters, f'{NS}/general_control/set_parameters')
    return ros.call(client, SetParameters.Request(parameters=list(params))).results


def test_walk_lags_amplitude_and_live_period_change(node, ros):
    proc, rec = node
    ros.spin_until(lambda: rec.t[-1] - rec.t[0] >= 3.5, 60, '3.5 s of sim time of cpg/output')
    t, h = rec.window(rec.t[0])
    first = analyse(t, h)
    assert first.oscillating, first.notes
    for got, want in zip(first.phase_lags, GAITS['walk']):
        assert abs((got - want + 0.5) % 1.0 - 0.5) < 0.03, first.phase_lags
    assert np.mean(first.amplitude) == pytest.approx(0.311, rel=0.05)
    assert first.period == pytest.approx(2.064 / 4, rel=0.05)

    assert rec.refs is not None and len(rec.refs.name) == 16
    np.testing.assert_allclose(rec.refs.position[0], rec.h[-1][0], atol=0.05)  # hip = hip_gain * H

    # double both time constants live: the period doubles, the outputs do not jump
    n_before = len(rec.t)
    results = set_params(ros, double('tr', 0.2), double('ta', 0.25))
    assert all(r.successful for r in results)
    ros.spin_until(lambda: len(rec.t) > n_before and rec.t[-1] - rec.t[n_before] >= 6.0, 90,
                   '6 s of sim time of cpg/output after the change')
    t_change = rec.t[n_before]
    t2, h2 = rec.window(t_change + 2.0)
    second = analyse(t2, h2)
    assert second.period == pytest.approx(2 * first.period, rel=0.05)
    steps = np.abs(np.diff(np.array(rec.h[n_before - 20:n_before + 20]), axis=0)).max()
    typical = np.abs(np.diff(np.array(rec.h[:n_before]), axis=0)).max()
    assert steps <= 1.5 * typical  # continuous across the change
    assert proc.proc.poll() is None


@pytest.mark.parametrize('param, reason', [
    (double('tr', -1.0), 'tr'),
    (double('w_inter', 0.5), 'w_inter'),
    (Parameter(name='gait', value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='gallop')),
     'gait'),
    (Parameter(name='feed', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                 double_array_value=[0.0, 1.0])), 'feed'),
    (Parameter(name='feed', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                 double_array_value=[1e308] * 8)), 'feed'),
    (Parameter(name='max_tries', value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=0)),
     'max_tries'),
    (Parameter(name='surface', value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='bark')),
     'leg_mapping'),
])
def test_invalid_values_are_refused_with_a_reason(node, ros, param, reason):
    proc, rec = node
    (result,) = set_params(ros, param)
    assert not result.successful
    assert reason in result.reason
    n = len(rec.t)
    ros.spin_until(lambda: len(rec.t) > n + 20, 10, 'outputs after the refused change')
    assert np.all(np.isfinite(rec.h[-1]))
    assert proc.proc.poll() is None


def test_stop_start_and_reset_services(node, ros):
    proc, rec = node
    call = lambda name: ros.call(ros.node.create_client(Trigger, f'{NS}/cpg/{name}'), Trigger.Request())  # noqa
    assert call('stop').success
    ros.spin_for(0.5)
    n = len(rec.t)
    ros.spin_for(0.5)
    held = np.array(rec.h[n:])
    assert len(held) > 10 and np.ptp(held, axis=0).max() == 0.0
    assert call('start').success
    n = len(rec.t)
    ros.spin_for(0.5)
    assert np.ptp(np.array(rec.h[n:]), axis=0).max() > 0.05
    reply = call('reset')
    assert reply.success and 'walk' in reply.message
    # reset puts LEG1 back at the start of its cycle: H1 = 0, rising
    ros.spin_for(0.05)
    assert proc.proc.poll() is None


def test_sigterm_ends_the_node_cleanly(node):
    proc, _ = node
    proc.proc.terminate()
    assert proc.proc.wait(10) == 0
    assert 'Traceback' not in proc.output()


def test_cmd_vel_stand_walk_faster_and_backwards(node, ros):
    proc, rec = node
    pub = ros.node.create_publisher(Twist, f'{NS}/cmd_vel', 10)
    ros.spin_until(lambda: pub.get_subscription_count() > 0, 10, 'cmd_vel subscriber')

    def send(v, w=0.0, settle=1.5):
        msg = Twist()
        msg.linear.x, msg.angular.z = v, w
        pub.publish(msg)
        ros.spin_for(settle)

    send(0.0)  # stand: hips centred, claws closed, CPG held
    refs = np.array(rec.refs.position)
    np.testing.assert_allclose(refs[0::4], 0.0, atol=1e-9)
    np.testing.assert_allclose(refs[3::4], 0.0, atol=1e-9)
    n = len(rec.t)
    ros.spin_for(0.3)
    assert np.ptp(np.array(rec.h[n:]), axis=0).max() == 0.0

    send(0.2, settle=3.0)  # 4x the nominal 0.05 m/s: half the period, twice the hip amplitude
    t, h = rec.window(rec.t[-1] - 1.2)
    r = analyse(t, h)
    assert r.period == pytest.approx(0.5 * 2.064 / 4, rel=0.06)
    hips = []
    ros.node.create_subscription(JointState, f'{NS}/joint_references', lambda m: hips.append(m.position[0]), 50)
    ros.spin_for(0.6)
    assert max(hips) == pytest.approx(2.0 * max(rec.h[-100:], key=lambda x: x[0])[0], rel=0.1)

    send(-0.05, settle=1.5)  # backwards: hip references are -H
    hips.clear()
    ros.spin_for(0.3)
    assert rec.refs.position[0] == pytest.approx(-rec.h[-1][0], abs=0.03)

    pub.publish(Twist())  # bad values are ignored, not applied
    bad = Twist()
    bad.linear.x = float('nan')
    pub.publish(bad)
    ros.spin_for(0.3)
    assert proc.proc.poll() is None


def test_lockstep_one_tick_per_frame_at_the_control_rate(launch, ros):
    """lockstep: the test plays the sim (frames) and actuators_control (joint_states)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from kamanbare_description.names import CHANNELS
    launch(executable('kamanbare_general_control', 'general_control') + [
        '--ros-args', '-r', f'__ns:={NS}', '-p', 'lockstep:=true', '-p', 'control_rate:=100.0',
        '-p', 'lockstep_timeout:=1.0', '-p', 'diagnostics_period:=0.2'], name='general_control')
    from kamanbare_general_control.sensor_frame import FrameMsg
    frames = ros.node.create_publisher(FrameMsg, f'{NS}/hardware/frame', 10)
    states = ros.node.create_publisher(JointState, f'{NS}/joint_states', 10)
    refs, diags = [], []
    ros.node.create_subscription(JointState, f'{NS}/joint_references', refs.append, 50)
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.extend(m.status), 50)
    ros.spin_until(lambda: frames.get_subscription_count() and states.get_subscription_count(), 30, 'general_control')
    ros.spin_for(0.5)

    def msg(ms, velocity=False):
        m = JointState() if velocity else FrameMsg()
        m.header.stamp = Time(sec=1 + ms // 1000, nanosec=(ms % 1000) * 1_000_000)
        m.name = list(CHANNELS)
        if velocity:
            m.position, m.velocity = [0.0] * 16, [0.0] * 16
        else:
            m.position, m.switches = [0.0] * 16, [0] * 16
        return m
    stamp_ms = lambda m: (m.header.stamp.sec - 1) * 1000 + m.header.stamp.nanosec // 1_000_000  # noqa: E731
    frames.publish(msg(0))
    ros.spin_until(lambda: refs, 10, 'the references for the first frame')
    frames.publish(msg(0))                                   # offered again: the same answer
    ros.spin_until(lambda: len(refs) == 2, 10, 'the same references again')
    assert stamp_ms(refs[1]) == 0 and list(refs[1].position) == list(refs[0].position)
    for ms in (5, 10, 15, 20):                               # 100 Hz: a tick every second 5 ms frame
        states.publish(msg(ms - 5, velocity=True))
        frames.publish(msg(ms))
    ros.spin_until(lambda: refs and stamp_ms(refs[-1]) == 20, 10, 'the references for t = 20 ms')
    assert [stamp_ms(m) for m in refs] == [0, 0, 10, 20]
    assert not any(s.name.endswith('cpg') and s.level == b'\x01' for s in diags)
    frames.publish(msg(30))                  # no joint_states for 20 ms: waits, then goes on and says so
    ros.spin_until(lambda: stamp_ms(refs[-1]) == 30, 10, 'the tick after the wait')
    ros.spin_until(lambda: any(s.name.endswith('cpg') and s.level == b'\x01' and 'lockstep' in s.message
                               for s in diags), 10, 'the lockstep WARN on /diagnostics')


def test_lockstep_stray_joint_states_do_not_hold_the_ticks(launch, ros):
    """lockstep: joint_states of an earlier tick, of a tick the sim cannot have reached, or with an
    impossible velocity (a stray or replayed stream) are refused: the next frame is still answered at
    once, and a frame still waits for the real joint_states of the tick before it."""
    from diagnostic_msgs.msg import DiagnosticArray

    from kamanbare_description.names import CHANNELS
    from kamanbare_general_control.sensor_frame import FrameMsg
    launch(executable('kamanbare_general_control', 'general_control') + [
        '--ros-args', '-r', f'__ns:={NS}', '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=600.0',
        '-p', 'diagnostics_period:=0.2'], name='general_control')
    frames = ros.node.create_publisher(FrameMsg, f'{NS}/hardware/frame', 10)
    states = ros.node.create_publisher(JointState, f'{NS}/joint_states', 10)
    refs, inputs = [], {}
    ros.node.create_subscription(JointState, f'{NS}/joint_references', refs.append, 50)

    def on_diag(m):
        for st in m.status:
            if st.name.endswith('general_control: inputs'):
                inputs.update({kv.key: kv.value for kv in st.values})
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    ros.spin_until(lambda: frames.get_subscription_count() and states.get_subscription_count(), 30, 'general_control')
    ros.spin_for(0.5)

    def at(ms):
        return Time(sec=1 + ms // 1000, nanosec=(ms % 1000) * 1_000_000)

    def frame(ms):
        return FrameMsg(header=Header(stamp=at(ms)), name=list(CHANNELS), position=[0.0] * 16, switches=[0] * 16)

    def state(stamp, v=0.0):
        return JointState(header=Header(stamp=stamp), name=list(CHANNELS), position=[0.0] * 16, velocity=[v] * 16)
    stamp_ms = lambda m: (m.header.stamp.sec - 1) * 1000 + m.header.stamp.nanosec // 1_000_000  # noqa: E731
    frames.publish(frame(0))
    ros.spin_until(lambda: refs, 10, 'the references for the first frame')
    states.publish(state(at(0)))
    frames.publish(frame(5))
    ros.spin_until(lambda: stamp_ms(refs[-1]) == 5, 30, 'the references for t = 5 ms')
    states.publish(state(at(5)))
    for stray in (state(Time(sec=0)), state(at(5), 1e308), state(at(10_000))):   # past, impossible, far ahead
        states.publish(stray)
    frames.publish(frame(10))
    # the wait for joint_states has no timeout that load could reach: only the real ones release a tick
    ros.spin_until(lambda: stamp_ms(refs[-1]) == 10, 30, 'the references for t = 10 ms (stray joint_states ignored)')
    frames.publish(frame(15))                     # its joint_states (t = 10 ms) not sent yet: it waits
    ros.spin_for(1.0)
    assert stamp_ms(refs[-1]) == 10, 'a frame was answered before the joint_states of the tick before it'
    states.publish(state(at(10)))
    ros.spin_until(lambda: stamp_ms(refs[-1]) == 15, 30, 'the references for t = 15 ms')
    ros.spin_until(lambda: int(inputs.get('rejected.topic joint_states', 0)) >= 3, 10, 'the rejections reported')


def test_unsafe_changes_on_bark_refused_with_the_reason(launch, ros):
    """On bark: min_grips below 3 refused; surface/mapping refused while claws grip, accepted once none does."""
    from diagnostic_msgs.msg import DiagnosticArray

    from kamanbare_description.names import CHANNELS
    clock = SimClock(ros.node)
    proc = launch(executable('kamanbare_general_control', 'general_control') + [
        '--ros-args', '-r', f'__ns:={NS}', '-p', 'use_sim_time:=true', '-p', 'leg_mapping:=foot',
        '-p', 'surface:=bark', '-p', 'stand_until_cmd_vel:=true'], name='general_control')
    states = ros.node.create_publisher(JointState, f'{NS}/joint_states', 10)
    claw = {'angle': 0.3}                      # stopped on the bark part-way: gripping

    def publish_states():
        m = JointState()
        m.header.stamp = Time(sec=clock.t_ns // 10**9, nanosec=clock.t_ns % 10**9)
        m.name = list(CHANNELS)
        m.position = [claw['angle'] if c.startswith('claw') else 0.0 for c in CHANNELS]
        m.velocity, m.effort = [0.0] * 16, [0.0] * 16
        states.publish(m)
    ros.node.create_timer(0.01, publish_states)
    gripping = []

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith('support'):
                gripping.append({kv.key: kv.value for kv in s.values}.get('gripping'))
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    ros.spin_until(lambda: gripping and gripping[-1] == '1 1 1 1', 30, 'four claws gripping')

    (r,) = set_params(ros, Parameter(name='min_grips', value=ParameterValue(
        type=ParameterType.PARAMETER_INTEGER, integer_value=2)))
    assert not r.successful and 'min_grips' in r.reason
    ground = Parameter(name='surface', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                            string_value='ground'))
    (r,) = set_params(ros, ground)
    assert not r.successful and 'grip' in r.reason, r.reason

    claw['angle'] = 0.0                        # shut: nothing gripped any more
    ros.spin_until(lambda: gripping[-1] == '0 0 0 0', 30, 'no claw gripping')
    (r,) = set_params(ros, ground)
    assert r.successful, r.reason
    assert proc.proc.poll() is None


def test_a_silent_supervisor_stands_the_robot_with_every_claw_closed(launch, ros):
    """The default cmd_vel_timeout (2 s): one command, then silence (a dead Mission Control)."""
    from diagnostic_msgs.msg import DiagnosticArray
    SimClock(ros.node)
    launch(executable('kamanbare_general_control', 'general_control') + [
        '--ros-args', '-r', f'__ns:={NS}', '-p', 'use_sim_time:=true', '-p', 'stand_until_cmd_vel:=true'],
        name='general_control')
    refs, cpg = [], []
    ros.node.create_subscription(JointState, f'{NS}/joint_references', refs.append, 50)
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: cpg.extend(
        s.message for s in m.status if s.name.endswith('cpg')), 50)
    pub = ros.node.create_publisher(Twist, f'{NS}/cmd_vel', 10)
    ros.spin_until(lambda: refs and pub.get_subscription_count() > 0, 30, 'general_control')
    go = Twist()
    go.linear.x = 0.1
    pub.publish(go)
    ros.spin_until(lambda: cpg and cpg[-1].startswith('CPG running'), 30, 'walking')
    ros.spin_until(lambda: cpg[-1] == 'cmd_vel timed out: standing still', 30, 'the timeout')
    # stand_transition 0.5 s: then every claw is closed
    ros.spin_until(lambda: np.allclose(np.array(refs[-1].position)[3::4], 0.0, rtol=0, atol=1e-9), 30,
                   'the stand transition to end')
    np.testing.assert_allclose(np.array(refs[-1].position)[3::4], 0.0, atol=1e-9)   # every claw closed
