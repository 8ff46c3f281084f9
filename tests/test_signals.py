"""Every process of the graph survives further SIGINTs during its shutdown and exits 0 without a traceback.

A Ctrl-C in the terminal of ``ros2 launch`` signals the whole process group and launch forwards its
own SIGINT too, so each node gets SIGINT at least twice; the second can arrive at any point of the
shutdown. Here each process gets three: a first, one 0.1 s later (inside the shutdown: this once
crashed a node with SIGSEGV in rclpy's signal handler) and one 0.3 s after that.
"""

from __future__ import annotations

import signal
import time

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
