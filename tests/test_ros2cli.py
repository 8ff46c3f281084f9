"""The workspace checked with the real ROS 2 Jazzy tools, as a ROS user would use them.

``../shared/ros2cli/build DIR requirements.txt`` (beside the repository) builds the real ``ros2``
CLI and ``launch``/``launch_ros`` on top of the project's pinned rclpy wheels. The session builds
it once into a cache folder (``$KAMANBARE_ROS2CLI_DIR``, default ``~/.cache/kamanbare/ros2cli``);
the build script itself leaves an up-to-date folder alone (where the home folder is not writable,
the session builds into its temporary folder). Without ``../shared/ros2cli`` every test here is
skipped with that reason. Select them with ``-m ros2cli`` (the two-host test also with ``-m netns``).

The README's "With a ROS 2 Jazzy install" section is executed: each of its bash blocks with
``ros2`` commands runs here line by line (``&`` starts a command in the background in its own
process group, as a terminal job; ``# Ctrl-C`` signals those groups with SIGINT, as a terminal's
Ctrl-C does), and a ``# prints: TEXT`` comment must be what the command prints.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import re
import shlex
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros2cli

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / 'shared' / 'ros2cli'
INSTALL = ROOT / 'ros2_ws' / 'install'
README = ROOT / 'README.md'
NODES = ('sim', 'actuators_control', 'general_control', 'state_publisher', 'environmental_inspection',
         'mission_control', 'communication')
STARTED = re.compile(r'\[INFO\] \[([\w-]+)-(\d+)\]: process started with pid \[(\d+)\]')


def cache_dir() -> pathlib.Path:
    if os.environ.get('KAMANBARE_ROS2CLI_DIR'):
        return pathlib.Path(os.environ['KAMANBARE_ROS2CLI_DIR'])
    base = pathlib.Path(os.environ.get('XDG_CACHE_HOME') or pathlib.Path.home() / '.cache')
    return base / 'kamanbare' / 'ros2cli'


# ------------------------------------------------------------------------------------------- processes
def group_members(pgid: int) -> list:
    """PIDs of the live processes of process group ``pgid`` (zombies excluded)."""
    pids = []
    for stat in pathlib.Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] != 'Z' and int(fields[2]) == pgid:
            pids.append(int(stat.parent.name))
    return pids


def alive(pid: int) -> bool:
    """Whether ``pid`` runs a process of this project (a node or tool from ros2_ws, not zombie):
    a PID that ros2 launch reported is only signalled or counted while it is still one of ours."""
    try:
        state = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
        cmdline = pathlib.Path(f'/proc/{pid}/cmdline').read_bytes()
    except (OSError, IndexError):
        return False
    return state != 'Z' and b'kamanbare' in cmdline


@dataclasses.dataclass
class Job:
    """A command started in its own process group, as a shell starts a terminal job."""
    cmd: str
    proc: subprocess.Popen
    log: pathlib.Path

    def output(self) -> str:
        return self.log.read_text(errors='replace')

    def pids(self) -> dict:
        """'<name>-<n>' -> pid of every process ros2 launch reported starting."""
        return {f'{m[1]}-{m[2]}': int(m[3]) for m in STARTED.finditer(self.output())}

    def wait_for(self, pattern: str, timeout: float, what: str = '') -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = re.search(pattern, self.output())
            if m:
                return m
            if self.proc.poll() is not None:
                m = re.search(pattern, self.output())
                if m:
                    return m
                raise AssertionError(f'{self.cmd} ended (code {self.proc.returncode}) before {what or pattern}:\n'
                                     f'{self.output()[-4000:]}')
            time.sleep(0.2)
        raise AssertionError(f'timed out after {timeout:.0f} s waiting for {what or pattern} in the output of '
                             f'{self.cmd}:\n{self.output()[-4000:]}')

    def interrupt(self):
        """SIGINT to the job's whole process group: what Ctrl-C in its terminal does."""
        try:
            os.killpg(self.proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass

    def end(self, timeout: float = 20.0):
        """Teardown: SIGINT, SIGTERM, SIGKILL to the group and to every process launch reported."""
        extra = list(self.pids().values())
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            left = group_members(self.proc.pid) + [p for p in extra if alive(p)]
            if not left and self.proc.poll() is not None:
                break
            for pid in [self.proc.pid] + extra:
                try:
                    if pid == self.proc.pid:
                        os.killpg(pid, sig)
                    elif alive(pid):
                        os.kill(pid, sig)
                except (ProcessLookupError, PermissionError):
                    pass
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and (group_members(self.proc.pid) or
                                                   any(alive(p) for p in extra)):
                time.sleep(0.2)
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass


class Ros2:
    """The environment of ``. DIR/env.sh; . ros2_ws/install/setup.bash`` and commands run in it."""

    def __init__(self, env: dict, logs: pathlib.Path):
        self.env, self.logs, self.jobs = env, logs, []

    def run(self, cmd: str, cwd, timeout: float = 120.0, env: dict | None = None) -> subprocess.CompletedProcess:
        try:
            return subprocess.run(['bash', '-c', cmd], cwd=cwd, env=env or self.env, stdin=subprocess.DEVNULL,
                                  capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired as e:
            raise AssertionError(f'{cmd}: no end after {timeout:.0f} s; output: {e.stdout!r} {e.stderr!r}') from None

    def start(self, cmd: str, cwd, env: dict | None = None) -> Job:
        log = self.logs / f'job-{len(self.jobs)}.log'
        fh = open(log, 'wb')
        proc = subprocess.Popen(['bash', '-c', 'exec ' + cmd], cwd=cwd, env=env or self.env,
                                stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        fh.close()
        job = Job(cmd, proc, log)
        self.jobs.append(job)
        return job

    def end_jobs(self, failed: bool):
        for job in reversed(self.jobs):
            job.end()
            if failed:
                sys.stderr.write(f'\n----- {job.cmd} (pid {job.proc.pid}) -----\n{job.output()[-5000:]}\n')
        self.jobs.clear()


@pytest.fixture(scope='session')
def ros2_build(tmp_path_factory):
    if not (SHARED / 'build').is_file():
        pytest.skip(f'no ../shared/ros2cli beside the repository ({SHARED}): the real ros2 CLI and launch cannot be '
                    'built here')
    target = cache_dir()
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError:                       # no writable home: build for this session only
        target = tmp_path_factory.mktemp('ros2cli-build') / 'ros2cli'
    env = dict(os.environ, PYTHON=sys.executable)
    proc = subprocess.run(['bash', str(SHARED / 'build'), str(target), str(ROOT / 'requirements.txt')], env=env,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0:
        pytest.fail(f'{SHARED}/build {target} failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n'
                    f'{proc.stderr[-3000:]}')
    if not (INSTALL / 'setup.bash').is_file():
        pytest.fail(f'{INSTALL}/setup.bash is missing: run scripts/setup (colcon build) first')
    logs = tmp_path_factory.mktemp('ros2cli')
    base = {k: v for k, v in os.environ.items() if k != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'}
    base.update(ROS_LOG_DIR=str(logs / 'ros-log'), PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    base.pop('DISPLAY', None)
    script = (f'. {shlex.quote(str(target / "env.sh"))} >/dev/null; set +u; '
              f'. {shlex.quote(str(INSTALL / "setup.bash"))}; env -0')
    out = subprocess.run(['bash', '-c', script], env=base, capture_output=True, check=True).stdout.decode()
    ros_env = dict(item.split('=', 1) for item in out.split('\0') if '=' in item)
    for k in ('PWD', 'OLDPWD', 'SHLVL', '_'):
        ros_env.pop(k, None)
    assert pathlib.Path(ros_env['PATH'].split(':')[0], 'ros2').is_file()
    yield Ros2(ros_env, logs)
    subprocess.run(['bash', '-c', 'ros2 daemon stop'], env=ros_env, capture_output=True, timeout=60)


@pytest.fixture
def ros2(ros2_build, request):
    yield ros2_build
    failed = getattr(request.node, 'rep_call', None) is not None and request.node.rep_call.failed
    ros2_build.end_jobs(failed)


# ------------------------------------------------------------------------------------------- README
@dataclasses.dataclass
class Line:
    cmd: str                  # '' for a '# Ctrl-C' line
    background: bool = False
    prints: str = ''
    ctrl_c: bool = False


def readme_blocks() -> list:
    """The bash blocks of the README's ROS section, as lists of :class:`Line`."""
    text = README.read_text()
    section = text.split('\n## With a ROS 2 Jazzy install\n', 1)[1].split('\n## ', 1)[0]
    blocks = []
    for body in re.findall(r'```bash\n(.*?)```', section, re.S):
        lines, pending = [], ''
        for raw in body.splitlines():
            raw = raw.rstrip()
            if raw.endswith('\\') and not raw.lstrip().startswith('#'):
                pending += raw[:-1].rstrip() + ' '
                continue
            full, pending = (pending + raw.strip()).strip(), ''
            if not full:
                continue
            if full.startswith('#'):
                if full.lower().startswith('# ctrl-c'):
                    lines.append(Line('', ctrl_c=True))
                continue
            cmd, _, comment = full.partition('  # ')
            cmd = cmd.strip()
            prints = comment.strip()[len('prints: '):] if comment.strip().startswith('prints: ') else ''
            background = cmd.endswith(' &')
            lines.append(Line(cmd[:-2].strip() if background else cmd, background, prints))
        blocks.append(lines)
    return blocks


def block_with(start: str) -> list:
    found = [b for b in readme_blocks() if any(line.cmd.startswith(start) for line in b)]
    assert len(found) == 1, f'the README ROS section must have one block with {start!r}'
    return found[0]


RUN_BLOCK = 'ros2 run kamanbare_sim sim'
LAUNCH_BLOCK = 'ros2 launch kamanbare_bringup kamanbare.launch.py scenario:='
SETUP_COMMANDS = ('source ', 'scripts/setup', '. ')


def test_every_ros2_command_of_the_readme_is_checked():
    """Each ros2 command of the section is in a block this module runs (the set-up block aside)."""
    checked = block_with(RUN_BLOCK) + block_with(LAUNCH_BLOCK)
    for block in readme_blocks():
        for line in block:
            if line.cmd.startswith('ros2') or line.cmd.startswith('kill'):
                assert line in checked, f'README command not checked by tests/test_ros2cli.py: {line.cmd}'
            elif block not in (block_with(RUN_BLOCK), block_with(LAUNCH_BLOCK)):
                assert line.cmd.startswith(SETUP_COMMANDS), f'README set-up line not understood: {line.cmd}'


def check_prints(line: Line, result: subprocess.CompletedProcess):
    out = result.stdout + result.stderr
    if line.prints:
        assert line.prints in out, f'{line.cmd}\nREADME says it prints: {line.prints}\nit printed:\n{out[-3000:]}'


def no_traceback(text: str, what: str):
    assert 'Traceback' not in text and 'KeyboardInterrupt' not in text, f'{what}:\n{text[-5000:]}'


# ------------------------------------------------------------------------------------------- watching
class StatusWatch:
    """mission/status (latched) seen from the test, through its own rclpy node."""

    def __init__(self, ros, namespace='/kamanbare'):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from kamanbare_interfaces.msg import MissionStatus
        from kamanbare_mission.status_msg import to_dict
        self.ros, self.last, self.to_dict = ros, None, to_dict
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
        ros.node.create_subscription(MissionStatus, f'{namespace}/mission/status', self._on, qos)

    def _on(self, msg):
        self.last = self.to_dict(msg)

    def wait(self, predicate, timeout: float, what: str):
        try:
            return self.ros.spin_until(lambda: self.last is not None and predicate(self.last), timeout, what)
        except AssertionError as e:
            raise AssertionError(f'{e}; last status: {json.dumps(self.last)[:1500]}') from None


def node_names(ros) -> set:
    return {f'{ns.rstrip("/")}/{n}' for n, ns in ros.node.get_node_names_and_namespaces()}


def wait_nodes(ros, names, timeout=180.0, namespace='/kamanbare'):
    want = {f'{namespace}/{n}' for n in names}
    ros.spin_until(lambda: want <= node_names(ros), timeout, f'nodes {sorted(want - node_names(ros))}')


# ------------------------------------------------------------------------------------------- tests
def test_ros2_knows_the_packages_and_the_launch_arguments(ros2, tmp_path):
    r = ros2.run('ros2 pkg executables kamanbare_mission', tmp_path)
    assert r.returncode == 0, r.stderr
    assert {'kamanbare_mission communication', 'kamanbare_mission mission_control',
            'kamanbare_mission environmental_inspection'} <= set(r.stdout.splitlines())
    r = ros2.run('ros2 pkg list', tmp_path)
    assert {'kamanbare_sim', 'kamanbare_actuators', 'kamanbare_general_control', 'kamanbare_mission',
            'kamanbare_bringup', 'kamanbare_bag', 'kamanbare_evaluation'} <= set(r.stdout.split())
    r = ros2.run('ros2 pkg executables kamanbare_bag', tmp_path)
    assert {'kamanbare_bag record', 'kamanbare_bag play', 'kamanbare_bag info',
            'kamanbare_bag reindex'} <= set(r.stdout.splitlines()), r.stdout
    r = ros2.run('ros2 launch kamanbare_bringup kamanbare.launch.py --show-args', tmp_path)
    assert r.returncode == 0, r.stderr
    from kamanbare_bringup import graph as gr
    for name in ['scenario', 'namespace', 'out', 'nodes', *gr.load_graph(gr.source_graph_path())['arguments']]:
        assert f"'{name}':" in r.stdout


def test_the_readme_nodes_one_by_one_with_ros2_run(ros2, ros, tmp_path):
    """The README's ros2 run block: every node with its parameters, topics, parameters, services, Ctrl-C."""
    block = block_with(RUN_BLOCK)
    watch = StatusWatch(ros)
    jobs = []
    waited = False
    for line in block:
        if line.ctrl_c:
            for job in jobs:
                job.interrupt()
            for job in jobs:
                try:
                    code = job.proc.wait(60)
                except subprocess.TimeoutExpired:
                    raise AssertionError(f'{job.cmd}: still running 60 s after SIGINT:\n'
                                         f'{job.output()[-3000:]}') from None
                assert code == 0, f'{job.cmd}: exit code {code}\n{job.output()[-3000:]}'
                no_traceback(job.output(), job.cmd)
                assert not group_members(job.proc.pid), f'{job.cmd}: processes left {group_members(job.proc.pid)}'
            jobs = []
            continue
        if line.background:
            jobs.append(ros2.start(line.cmd, tmp_path))
            continue
        if not waited and jobs:
            wait_nodes(ros, NODES)
            watch.wait(lambda s: s['state'] == 'idle', 120.0, 'Mission Control idle')
            waited = True
        r = ros2.run(line.cmd, tmp_path, timeout=120)
        assert r.returncode == 0, f'{line.cmd}: exit code {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}'
        check_prints(line, r)
        if 'topic echo' in line.cmd:
            assert r.stdout.rstrip().endswith('---'), r.stdout[-1000:]
    assert not jobs, 'the README block must end its background nodes with a "# Ctrl-C" line'


def test_launch_the_graph_run_a_mission_ctrl_c_and_read_the_bag(ros2, ros, tmp_path):
    """The README's launch block: all nodes up, the mission through mission/command, Ctrl-C to the
    launch's process group ends every process cleanly (the recorder last), the bag is complete."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    block = block_with(LAUNCH_BLOCK)
    watch = StatusWatch(ros)
    launch = None
    sent = []
    for line in block:
        if line.ctrl_c:
            watch.wait(lambda s: s['state'] == 'holding' and any(h['from'] == 'climbing' for h in s['history']),
                       300.0, 'Mission Control holding after the climb_to')
            assert watch.last['reason'].startswith('reached') and watch.last['height_m'] > 0.2, watch.last
            launch.interrupt()
            try:
                code = launch.proc.wait(120)
            except subprocess.TimeoutExpired:
                raise AssertionError(f'ros2 launch still running 120 s after SIGINT:\n'
                                     f'{launch.output()[-4000:]}') from None
            out = launch.output()
            assert code == 0, out[-4000:]
            no_traceback(out, 'ros2 launch')
            pids = launch.pids()
            assert sorted(re.sub(r'-\d+$', '', k) for k in pids) == sorted(('recorder',) + NODES)
            for name in pids:
                assert f'[INFO] [{name}]: process has finished cleanly' in out, f'{name}:\n{out[-4000:]}'
            assert 'process has died' not in out
            stop_recorder = out.index("sending signal 'SIGINT' to process[recorder-")
            for name in pids:
                if not name.startswith('recorder'):
                    assert out.index(f'[INFO] [{name}]: process has finished cleanly') < stop_recorder
            assert not group_members(launch.proc.pid) and not any(alive(p) for p in pids.values())
            continue
        if line.background:
            assert line.cmd.startswith('ros2 launch')
            launch = ros2.start(line.cmd, tmp_path)
            continue
        if launch is not None and launch.proc.poll() is None and not sent:
            wait_nodes(ros, NODES + ('kamanbare_bag_recorder',))
            watch.wait(lambda s: s['state'] == 'idle', 120.0, 'Mission Control idle')
        r = ros2.run(line.cmd, tmp_path, timeout=120)
        assert r.returncode == 0, f'{line.cmd}: exit code {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}'
        check_prints(line, r)
        if 'mission/command' in line.cmd or 'mission/climb_to' in line.cmd:
            sent.append(line.cmd)
    assert launch is not None and sent, 'the README launch block must start the launch and send a command'
    out_arg = re.search(r'out:=(\S+)', launch.cmd)
    bag = tmp_path / out_arg[1] / 'bag'
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        topics = {c.topic: c for c in reader.connections}
        for t in ('/clock', '/kamanbare/joint_states', '/kamanbare/cpg/output', '/kamanbare/joint_references',
                  '/kamanbare/mission/status', '/kamanbare/mission/command', '/kamanbare/mission/reply',
                  '/kamanbare/battery', '/kamanbare/ground_truth/odom'):
            assert t in topics, f'{t} not in the bag ({sorted(topics)})'
        commands = [json.loads(store.deserialize_cdr(raw, c.msgtype).data)['command']
                    for c, _, raw in reader.messages(connections=[topics['/kamanbare/mission/command']])]
        counted = sum(1 for _ in reader.messages())
        assert counted == reader.message_count
    assert [c for c in commands if c in ('set_gait', 'climb_to')] == ['set_gait']    # climb_to: the action


def test_launch_without_the_recorder_restarts_on_failure_only_and_ends_with_the_sim(ros2, ros, tmp_path):
    """record:=false: the launch makes the run folder, communication writes its free port there;
    on-failure restarts at most max_restarts times and never after a clean exit; the required sim's
    end shuts the launch down."""
    from kamanbare_bringup import graph as gr
    graph = gr.load_graph(gr.source_graph_path())
    comm = next(n for n in graph['nodes'] if n['name'] == 'communication')
    assert comm['restart'] == 'on-failure'
    limit = int(comm.get('max_restarts', 3))
    run = tmp_path / 'run'
    launch = ros2.start(f'ros2 launch kamanbare_bringup kamanbare.launch.py scenario:=idle record:=false '
                        f'real_time_factor:=0.0 out:={run}', tmp_path)
    m = launch.wait_for(r'\[communication-\d+\] .*listening on 127\.0\.0\.1:(\d+)', 180.0, 'communication listening')
    assert (run / 'communication.port').read_text().strip() == m[1] and int(m[1]) != 0
    assert not (run / 'bag').exists() and 'recorder' not in ''.join(launch.pids())
    wait_nodes(ros, NODES)

    def current(name):
        return max(((k, p) for k, p in launch.pids().items() if k.rsplit('-', 1)[0] == name),
                   key=lambda kp: int(kp[0].rsplit('-', 1)[1]))

    for n in range(1, limit + 2):
        key, pid = current('communication')
        os.kill(pid, signal.SIGKILL)
        launch.wait_for(re.escape(f'] [{key}]: process has died [pid {pid}, exit code -9'), 60.0)
        if n <= limit:
            launch.wait_for(re.escape(f'[graph] communication exited with code -9: restarting it in 1 s ({n}/{limit})'),
                            60.0)
            deadline = time.monotonic() + 60.0
            while current('communication')[0] == key:
                assert time.monotonic() < deadline, launch.output()[-3000:]
                time.sleep(0.2)
        else:
            launch.wait_for(re.escape(f'[graph] communication exited with code -9; not restarted ({limit} restarts'),
                            60.0)
    key, pid = current('environmental_inspection')
    os.kill(pid, signal.SIGINT)                     # a clean exit (0): on-failure does not restart it
    launch.wait_for(re.escape(f'[INFO] [{key}]: process has finished cleanly [pid {pid}]'), 60.0)
    key, pid = current('sim')
    os.kill(pid, signal.SIGKILL)
    launch.wait_for(re.escape('[graph] required node sim exited with code -9: shutting down'), 60.0)
    try:
        launch.proc.wait(120)
    except subprocess.TimeoutExpired:
        raise AssertionError(f'the launch did not end after the sim died:\n{launch.output()[-4000:]}') from None
    out = launch.output()
    no_traceback(out, 'ros2 launch')
    assert re.findall(r'\[graph\] (\S+) exited with code \S+: restarting', out) == ['communication'] * limit
    assert len([k for k in launch.pids() if k.startswith('communication-')]) == limit + 1
    assert len([k for k in launch.pids() if k.startswith('environmental_inspection-')]) == 1
    for name in ('actuators_control', 'general_control', 'mission_control'):
        assert re.search(rf'\[INFO\] \[{name}-\d+\]: process has finished cleanly', out), out[-4000:]
    assert not group_members(launch.proc.pid)


def test_gui_without_a_display_ends_the_launch_at_once_with_the_reason(ros2, tmp_path):
    env = {k: v for k, v in ros2.env.items() if k not in ('DISPLAY', 'WAYLAND_DISPLAY')}
    r = ros2.run(f'ros2 launch kamanbare_bringup kamanbare.launch.py gui:=true out:={tmp_path / "run"}', tmp_path,
                 timeout=120, env=env)
    out = r.stdout + r.stderr
    assert r.returncode != 0, out
    assert 'there is no display (DISPLAY is not set) for the PyBullet window' in out, out
    assert 'process started' not in out


# ------------------------------------------------------------------------------------------- two hosts
ROBOT_NODES = ('actuators_control', 'general_control', 'state_publisher', 'environmental_inspection', 'mission_control',
               'communication')
STATION_NODES = ('recorder', 'sim')


@pytest.fixture
def two_hosts():
    """Two network namespaces joined by a veth pair: (robot, workstation) as (name, address)."""
    import shutil
    if os.geteuid() != 0:
        pytest.skip('network namespaces need root (ip netns add)')
    if not shutil.which('ip'):
        pytest.skip('no ip command (iproute2) to make network namespaces')
    tag = f'{os.getpid() % 100000}'
    hosts = [(f'kbrobot{tag}', '10.231.7.1'), (f'kbstation{tag}', '10.231.7.2')]
    made = []

    def ip(*args):
        r = subprocess.run(['ip', *args], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f'ip {" ".join(args)}: {r.stderr.strip()}')

    try:
        for name, _ in hosts:
            ip('netns', 'add', name)
            made.append(name)
        ip('link', 'add', f'kbr{tag}', 'netns', hosts[0][0], 'type', 'veth', 'peer', 'name', f'kbs{tag}',
           'netns', hosts[1][0])
        for (name, addr), dev in zip(hosts, (f'kbr{tag}', f'kbs{tag}')):
            ip('-n', name, 'addr', 'add', f'{addr}/24', 'dev', dev)
            ip('-n', name, 'link', 'set', dev, 'up')
            ip('-n', name, 'link', 'set', 'lo', 'up')
            ip('-n', name, 'route', 'add', '224.0.0.0/4', 'dev', dev)
    except RuntimeError as e:
        for name in made:
            subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
        pytest.skip(f'cannot make network namespaces here: {e}')
    yield hosts
    for name in made:
        subprocess.run(['ip', 'netns', 'del', name], capture_output=True)


@pytest.mark.netns
def test_the_graph_split_across_two_hosts(ros2, two_hosts, tmp_path):
    """Controllers on the robot, sim and recorder on the workstation: two launches with nodes:=, in
    two network namespaces (UDPv4 only, no shared memory), one domain; the mission runs, the bag
    on the workstation holds the robot's topics."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    (robot, robot_ip), (station, station_ip) = two_hosts

    def host_env(peer):
        return dict(ros2.env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', ROS_STATIC_PEERS=peer,
                    FASTDDS_BUILTIN_TRANSPORTS='UDPv4')

    robot_env, station_env = host_env(station_ip), host_env(robot_ip)
    run = tmp_path / 'station'
    launch = 'ros2 launch kamanbare_bringup kamanbare.launch.py scenario:=walk'
    on_station = ros2.start(f'ip netns exec {station} {launch} nodes:={",".join(STATION_NODES)} out:={run}',
                            tmp_path, env=station_env)
    on_robot = ros2.start(f'ip netns exec {robot} {launch} nodes:={",".join(ROBOT_NODES)} out:={tmp_path / "robot"}',
                          tmp_path, env=robot_env)
    on_robot.wait_for(r'listening on 127\.0\.0\.1:\d+', 180.0, 'communication on the robot')
    on_station.wait_for(r'Recording to', 180.0, 'the recorder on the workstation')

    def status():
        r = ros2.run(f'ip netns exec {station} ros2 service call /kamanbare/mission/get_status '
                     'std_srvs/srv/Trigger', tmp_path, timeout=120, env=station_env)
        m = re.search(r"message='(.*)'\)", r.stdout)
        return json.loads(m[1]) if m else None

    def send(n, command, args):
        data = json.dumps({'id': n, 'command': command, 'args': args})
        r = ros2.run(f'ip netns exec {station} ros2 topic pub --once -w 2 --keep-alive 3 /kamanbare/mission/command '
                     f'std_msgs/msg/String {shlex.quote(json.dumps({"data": data}))}', tmp_path, env=station_env)
        assert r.returncode == 0, r.stderr

    deadline = time.monotonic() + 180.0
    resets = 0
    while (s := status()) is None or s['state'] != 'idle':
        assert time.monotonic() < deadline, f'Mission Control on the robot not idle from the workstation: {s}'
        if s is not None and s['state'] == 'fault':
            # a start-up silence counted as a fault on a loaded machine: what an operator does, reset
            resets += 1
            send(100 + resets, 'reset', {})
        time.sleep(1.0)
    for i, (command, args) in enumerate((('set_gait', {'gait': 'walk', 'speed': 0.1}), ('climb_to', {'height': 0.2}))):
        send(i + 1, command, args)
    deadline = time.monotonic() + 300.0
    while not ((s := status()) and s['state'] == 'holding' and any(h['from'] == 'climbing' for h in s['history'])):
        assert time.monotonic() < deadline, f'no climb to holding: {s}'
        time.sleep(2.0)
    assert s['reason'].startswith('reached') and s['height_m'] > 0.1, s
    for job in (on_robot, on_station):
        job.interrupt()
    for job in (on_robot, on_station):
        assert job.proc.wait(120) == 0, job.output()[-4000:]
        no_traceback(job.output(), job.cmd)
    assert 'process has died' not in on_robot.output() + on_station.output()
    link = json.loads(subprocess.run(['ip', '-n', robot, '-s', '-j', 'link', 'show', 'type', 'veth'],
                                     capture_output=True, text=True, check=True).stdout)[0]['stats64']
    assert link['rx']['bytes'] > 1 << 20 and link['tx']['bytes'] > 1 << 20, link   # the traffic went over the veth
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(run / 'bag') as reader:
        counts = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        for t in ('/kamanbare/joint_states', '/kamanbare/cpg/output', '/kamanbare/joint_references',
                  '/kamanbare/mission/status', '/kamanbare/mission/reply', '/kamanbare/inspection/height', '/clock'):
            assert counts.get(t, 0) > 0, f'{t}: {counts.get(t)} messages in the workstation bag'
        command = next(c for c in reader.connections if c.topic == '/kamanbare/mission/command')
        sent = [json.loads(store.deserialize_cdr(raw, command.msgtype).data)['command']
                for _, _, raw in reader.messages(connections=[command])]
    assert [c for c in sent if c != 'reset'] == ['set_gait', 'climb_to']
