"""kamanbare_common: parameters, diagnostics, stamps, QoS and the node main (exit codes, signals)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from kamanbare_common import diagnostics, qos, stamps
from kamanbare_common.node import error_line
from kamanbare_common.params import ParameterError, declare


def node_with(ros, **overrides):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    return Node('params_probe', context=ros.context,
                parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_declare_gives_a_read_only_ranged_parameter(ros):
    n = node_with(ros, rate=20.0)
    try:
        assert declare(n, 'rate', 50.0, 'output rate [Hz]', 0.0, 100.0) == 20.0
        assert declare(n, 'count', 3, 'how many', 1, 4) == 3
        d = n.describe_parameter('rate')
        assert d.read_only and d.description == 'output rate [Hz]'
        assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 100.0)
        assert n.describe_parameter('count').integer_range[0].to_value == 4
        from rclpy.parameter import Parameter
        assert not n.set_parameters([Parameter('rate', value=30.0)])[0].successful   # read-only
        assert declare(n, 'speed', 1.0, 'speed', 0.0, 2.0, dynamic=True) == 1.0
        assert n.set_parameters([Parameter('speed', value=1.5)])[0].successful
        assert not n.set_parameters([Parameter('speed', value=3.0)])[0].successful    # still ranged
    finally:
        n.destroy_node()


@pytest.mark.parametrize('given, default, words', [
    (500.0, 50.0, ['parameter rate', '500.0', 'out of range [0, 100]', 'output rate']),
    ('fast', 50.0, ['parameter rate', "'fast'", 'string', 'expected a float']),
    (7, 3, ['parameter rate', '7', 'out of range [0, 4]']),
    (math.nan, 50.0, ['parameter rate', 'nan is out of range']),
])
def test_a_refused_value_names_the_parameter_and_the_reason(ros, given, default, words):
    n = node_with(ros, rate=given)
    hi = 100.0 if isinstance(default, float) else 4
    try:
        with pytest.raises(ParameterError) as e:
            declare(n, 'rate', default, 'output rate [Hz]', type(default)(0), hi)
        text = str(e.value)
        assert '\n' not in text
        for w in words:
            assert w in text, text
        assert e.value.name == 'rate' and isinstance(e.value, ValueError)
    finally:
        n.destroy_node()


def test_diagnostics_builders():
    s = diagnostics.status('sim: battery', diagnostics.WARN, 'low' * 300, {'voltage': 11.1, 'ok': False},
                           hardware_id='/kamanbare')
    assert s.level == b'\x01' and diagnostics.level_of(s) == 1 and len(s.message) == diagnostics.MESSAGE_MAX
    assert s.hardware_id == '/kamanbare' and [(kv.key, kv.value) for kv in s.values] == [
        ('voltage', '11.1'), ('ok', 'False')]
    assert diagnostics.level_byte(b'\x02') == b'\x02' and diagnostics.level_of(3) == 3
    with pytest.raises(ValueError):
        diagnostics.level_byte(4)
    a = diagnostics.array(stamps.to_msg(1.5), [s])
    assert a.header.stamp.sec == 1 and a.header.stamp.nanosec == 500_000_000 and a.status[0].name == 'sim: battery'


def test_stamps_round_trip():
    for t in (0.0, 0.005, 1.0, 12345.678901234):
        m = stamps.to_msg(t)
        assert abs(stamps.to_sec(m) - t) < 1e-9 and stamps.to_ns(m) == round(t * 1e9)
    for bad in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            stamps.to_msg(bad)


def test_qos_profiles():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    assert qos.LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.LATCHED.depth == 1
    assert qos.LATCHED.reliability == ReliabilityPolicy.RELIABLE
    assert qos.sensor_data(200).reliability == ReliabilityPolicy.BEST_EFFORT and qos.sensor_data(200).depth == 200
    assert qos.reliable(100).reliability == ReliabilityPolicy.RELIABLE
    assert qos.SENSOR_DATA.reliability == ReliabilityPolicy.BEST_EFFORT


def test_error_line_is_one_line():
    assert error_line('sim', ValueError('bad\n  world')) == 'sim: error: bad world'


def test_only_the_executors_the_spin_once_loops_can_use():
    from kamanbare_common.node import EXECUTORS, make_executor
    assert EXECUTORS == ('events', 'single')
    for bad in ('multi', 'threads'):
        with pytest.raises(ValueError, match="executor must be one of"):
            make_executor(bad)


NODE = textwrap.dedent('''
    import sys
    from rclpy.node import Node
    from kamanbare_common.node import run_node
    from kamanbare_common.params import declare

    class Probe(Node):
        def __init__(self):
            super().__init__('probe')
            declare(self, 'rate', 50.0, 'output rate [Hz]', 0.0, 100.0)
            self.create_timer(0.01, lambda: None)
            self.get_logger().info('probe ready')

    sys.exit(run_node(Probe, sys.argv, 'probe', executor=sys.argv[1]))
''')


@pytest.mark.node
@pytest.mark.parametrize('executor', ['events', 'single'])
def test_main_exit_codes(tmp_path, executor):
    from kamanbare_testing import child_env
    script = tmp_path / 'probe.py'
    script.write_text(NODE)
    r = subprocess.run([sys.executable, str(script), executor, '--ros-args', '-p', 'rate:=500.0'],
                       capture_output=True, text=True, timeout=60, env=child_env())
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('probe: error: parameter rate: 500.0 is out of range'), r.stderr
    p = subprocess.Popen([sys.executable, str(script), executor], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, env=child_env())
    out = ''
    while 'probe ready' not in out:
        line = p.stdout.readline()
        assert line, out
        out += line
    for _ in range(3):                   # the first stops it, the later ones (during the shutdown) are ignored
        p.send_signal(signal.SIGINT)
        time.sleep(0.1)
    rest, _ = p.communicate(timeout=30)
    assert p.returncode == 0 and 'Traceback' not in rest, out + rest


FLAG_NODE = textwrap.dedent('''
    import sys
    import time
    import rclpy
    from kamanbare_common.node import run_node

    stop = []

    def loop(node, executor, signals):
        print('loop ready', flush=True)
        while not stop:
            executor.spin_once(timeout_sec=0.05)
        # a signal only set the flag: the context is still up, the loop ends by itself
        print(f'flag set, context ok: {rclpy.ok()}', flush=True)
        time.sleep(0.5)                  # later signals arrive here and are ignored

    sys.exit(run_node(lambda: rclpy.create_node('flag_probe'), sys.argv, 'flag_probe', executor='single',
                      loop=loop, on_signal=lambda: stop.append(1)))
''')


@pytest.mark.node
def test_on_signal_only_sets_a_flag_and_later_signals_are_ignored(tmp_path):
    from kamanbare_testing import child_env
    script = tmp_path / 'flag_probe.py'
    script.write_text(FLAG_NODE)
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, env=child_env())
    out = ''
    while 'loop ready' not in out:
        line = p.stdout.readline()
        assert line, out
        out += line
    for _ in range(3):
        p.send_signal(signal.SIGINT)
        time.sleep(0.1)
    rest, _ = p.communicate(timeout=30)
    assert p.returncode == 0 and 'Traceback' not in rest, out + rest
    assert 'flag set, context ok: True' in rest, out + rest
