"""Every process of the graph survives further SIGINTs during its shutdown and exits 0 without a traceback;
every node refuses a bad parameter with exit code 2 and one line naming it.

A Ctrl-C in the terminal of ``ros2 launch`` signals the whole process group and launch forwards its
own SIGINT too, so each node gets SIGINT at least twice; the second can arrive at any point of the
shutdown. Here each process gets three: a first, one 0.1 s later (inside the shutdown: this once
crashed a node with SIGSEGV in rclpy's signal handler) and one 0.3 s after that.
"""

from __future__ import annotations

import signal
import time

import pytest

from kamanbare_testing import child_env, executable

NS = '/sigtest'
NODES = {
    # node name: (package, executable, extra arguments)
    'sim': ('kamanbare_sim', 'sim', ['-p', 'use_sim_time:=false']),
    'actuators_control': ('kamanbare_actuators', 'actuators_control', []),
    'general_control': ('kamanbare_general_control', 'general_control', []),
    'environmental_inspection': ('kamanbare_mission', 'environmental_inspection', []),
    'mission_control': ('kamanbare_mission', 'mission_control', []),
    'communication': ('kamanbare_mission', 'communication', ['-p', 'port:=0']),
}


def test_every_node_survives_repeated_sigint_during_shutdown(launch, ros, tmp_path):
    procs = {}
    for name, (package, exe, extra) in NODES.items():
        args = ['--ros-args', '-r', f'__ns:={NS}', *extra]
        if name == 'communication':
            args += ['-p', f'port_file:={tmp_path / "run" / "communication.port"}']
        procs[name] = launch(executable(package, exe) + args, name=name, env=child_env())
    procs['recorder'] = launch(executable('kamanbare_bag', 'kamanbare-bag') + [
        'record', '--all', '--output', str(tmp_path / 'bag'), '--node-name', 'sig_recorder',
        '--ros-args', '-r', f'__ns:={NS}'], name='recorder', env=child_env())
    want = {f'{NS}/{n}' for n in NODES} | {f'{NS}/sig_recorder'}

    def seen():
        return {f'{ns.rstrip("/")}/{n}' for n, ns in ros.node.get_node_names_and_namespaces()}

    ros.spin_until(lambda: want <= seen(), 180.0, f'nodes {sorted(want - seen())}')
    # past start-up: the nodes publish (lockstep running), the recorder has subscribed, communication listens
    topics = [f'{NS}/{t}' for t in ('hardware/frame', 'joint_references', 'motor_commands', 'mission/status')]
    ros.spin_until(lambda: all(f"Subscribed to topic '{t}'" in procs['recorder'].output() for t in topics)
                   and (tmp_path / 'run' / 'communication.port').is_file(), 180.0,
                   'the recorder to subscribe to every node\'s topics')
    for gap in (None, 0.1, 0.3):
        if gap:
            time.sleep(gap)
        for p in procs.values():
            if p.proc.poll() is None:
                p.proc.send_signal(signal.SIGINT)
    for name, p in procs.items():
        code = p.proc.wait(60)
        out = p.output()
        assert code == 0, f'{name}: exit code {code}\n{out[-3000:]}'
        assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, f'{name}:\n{out[-3000:]}'
    assert (tmp_path / 'run' / 'communication.port').read_text().strip().isdigit()


BAD_PARAMETERS = {
    # node name: (package, executable, a parameter out of its range, what the line must say)
    'sim': ('kamanbare_sim', 'sim', 'physics_dt:=0.5', 'parameter physics_dt: 0.5 is out of range'),
    'actuators_control': ('kamanbare_actuators', 'actuators_control', 'lockstep_timeout:=0.0',
                          'parameter lockstep_timeout: 0.0 is out of range'),
    'general_control': ('kamanbare_general_control', 'general_control', 'gait:=gallop',
                        "parameter gait: 'gallop' is not one of walk"),
    'state_publisher': ('kamanbare_description', 'state_publisher', 'min_stance_legs:=9',
                        'parameter min_stance_legs: 9 is out of range [1, 4]'),
    'environmental_inspection': ('kamanbare_mission', 'environmental_inspection', 'sample_period_s:=abc',
                                 "parameter sample_period_s: 'abc' is a string, expected a float"),
    'mission_control': ('kamanbare_mission', 'mission_control', 'rate_hz:=1000.0',
                        'parameter rate_hz: 1000.0 is out of range'),
    'communication': ('kamanbare_mission', 'communication', 'port:=70000', 'parameter port: 70000 is out of range'),
    'web_station': ('kamanbare_mission', 'web_station', 'port:=-1', 'parameter port: -1 is out of range'),
}


@pytest.mark.node
def test_every_node_refuses_a_bad_parameter_with_exit_code_2_and_one_line(tmp_path):
    import subprocess
    for name, (package, exe, param, text) in BAD_PARAMETERS.items():
        r = subprocess.run(executable(package, exe) + ['--ros-args', '-r', f'__ns:={NS}', '-p', param],
                           capture_output=True, text=True, timeout=120, env=child_env())
        assert r.returncode == 2, f'{name}: exit code {r.returncode}\n{r.stderr[-3000:]}'
        assert 'Traceback' not in r.stderr + r.stdout, f'{name}:\n{r.stderr[-3000:]}'
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith(f'{name}: error: ') and text in last, f'{name}: {last!r}\n{r.stderr[-3000:]}'
