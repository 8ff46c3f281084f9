"""The foxglove_bridge node as a process, checked with a plain WebSocket client of the published
Foxglove WebSocket protocol, not with the SDK. The SDK's server names the protocol
``foxglove.sdk.v1``, the same messages as ``foxglove.websocket.v1`` under a new name (the SDK
refuses the old name in the handshake); the client offers both.

The test publishes a CpgState (a workspace type) and a latched URDF string; the client reads the ``advertise`` op,
subscribes, takes the binary message frames (opcode 0x01: subscription id, receive time, payload)
and decodes the CDR payload with the advertised ``ros2msg`` schema by rosbags' own parser, so the
schema text itself is checked. Then hostile clients: malformed and oversized frames, unknown ops,
forty clients, one that never reads; the bridge must go on serving and stay bounded in memory.

With the robot: the walk scenario's chain (sim, actuators_control, general_control, state_publisher
and the bridge, started from the graph description) walks on cmd_vel; the client subscribes to
``/tf``, ``/tf_static`` and ``robot_description``, decodes the TFMessages with the advertised schema
and checks that every frame the URDF's model needs is there and moves, as Foxglove's 3D panel shows it.
"""

import asyncio
import json
import math
import pathlib
import struct
import threading
import time

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from std_msgs.msg import String

from kamanbare_bringup import graph as gr
from kamanbare_description import urdf_text
from kamanbare_description.names import BASE_LINK, GROUND_TRUTH_FRAME, IMU_LINK, LINKS, ODOM_FRAME
from kamanbare_interfaces.msg import CpgState
from kamanbare_testing import executable

websockets = pytest.importorskip('websockets')
pytest.importorskip('foxglove')

NS = '/kamanbare'
SUBS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
URDF = '<robot name="kamanbare"><link name="base_link"/></robot>'


def rss_kib(pid: int) -> int:
    for line in pathlib.Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError('no VmRSS')


class Spinner:
    """Spins the test's node in a thread while the asyncio client runs in the main thread."""

    def __init__(self, ros):
        self.ros, self.stop = ros, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.is_set():
            self.ros.executor.spin_once(timeout_sec=0.02)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)


async def advertised(ws, topics, timeout=60.0):
    """{topic: channel} once every topic is advertised (the bridge discovers topics about every second)."""
    channels = {}
    deadline = time.monotonic() + timeout
    while not set(topics) <= set(channels):
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f'not advertised within {timeout:g} s: {sorted(set(topics) - set(channels))}; '
                                 f'have {sorted(channels)}')
        msg = await asyncio.wait_for(ws.recv(), left)
        if isinstance(msg, str):
            obj = json.loads(msg)
            if obj.get('op') == 'advertise':
                channels.update({c['topic']: c for c in obj['channels']})
    return channels


def decoder(channel):
    assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg'
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(channel['schema'], channel['schemaName']))
    return lambda payload: store.deserialize_cdr(payload, channel['schemaName'])


async def messages(ws, want: dict, timeout=30.0, subscribe=None):
    """{subscription id: [payload, ...]} until each id in ``want`` has at least that many.

    ``subscribe``: the subscribe op, sent again when the server answers that a channel it has just
    advertised is unknown (the SDK can advertise a new channel a moment before it accepts
    subscriptions to it)."""
    got = {sid: [] for sid in want}
    deadline = time.monotonic() + timeout
    while any(len(got[s]) < n for s, n in want.items()):
        try:
            msg = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
        except asyncio.TimeoutError:
            raise AssertionError(f'within {timeout:g} s got {[(s, len(m)) for s, m in got.items()]} messages, '
                                 f'wanted {want}') from None
        if isinstance(msg, str) and subscribe and 'unknown channel' in msg.lower():
            await asyncio.sleep(0.2)
            await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                sub for sub in subscribe['subscriptions'] if not got[sub['id']]]}))
        if isinstance(msg, bytes) and msg[0] == 0x01:
            sid, _t = struct.unpack_from('<IQ', msg, 1)
            if sid in got:
                got[sid].append(msg[13:])
    return got


def test_foxglove_clients_see_topics_with_schemas_and_cdr_and_survive_bad_clients(launch, ros, tmp_path):
    port_file = tmp_path / 'foxglove.port'
    bridge = launch(executable('kamanbare_bringup', 'foxglove_bridge') + [
        '--ros-args', '-r', f'__ns:={NS}', '-p', 'port:=0', '-p', f'port_file:={port_file}',
        '-p', 'discovery_interval_s:=0.2', '-p', 'message_backlog_size:=64'], name='foxglove_bridge')
    pub = ros.node.create_publisher(CpgState, f'{NS}/cpg/output', 10)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    ros.node.create_publisher(String, f'{NS}/robot_description', latched).publish(String(data=URDF))
    count = [0]

    def tick():
        count[0] += 1
        m = CpgState(gait='walk', running=True, leg=['LEG1', 'LEG2', 'LEG3', 'LEG4'],
                     output=[0.25, -0.5, 0.125, float(count[0])])
        m.header.stamp.sec = count[0]
        m.header.frame_id = 'cpg'
        pub.publish(m)
    ros.node.create_timer(0.01, tick)           # 100 Hz
    ros.spin_until(lambda: port_file.exists() and port_file.read_text().strip(), 60, 'the bridge to bind')
    url = f'ws://127.0.0.1:{int(port_file.read_text())}'

    async def client():
        async with websockets.connect(url, subprotocols=SUBS, max_size=1 << 24) as ws:
            assert ws.subprotocol == 'foxglove.sdk.v1'
            info = json.loads(await ws.recv())
            assert info['op'] == 'serverInfo'
            assert not {'clientPublish', 'parameters', 'services'} & set(info.get('capabilities', [])), info
            chans = await advertised(ws, [f'{NS}/cpg/output', f'{NS}/robot_description'])
            cpg, urdf = chans[f'{NS}/cpg/output'], chans[f'{NS}/robot_description']
            assert cpg['schemaName'] == 'kamanbare_interfaces/msg/CpgState'
            assert 'MSG: std_msgs/Header' in cpg['schema']            # the full concatenated definition
            sub = {'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': cpg['id']},
                                                        {'id': 2, 'channelId': urdf['id']}]}
            await ws.send(json.dumps(sub))
            got = await messages(ws, {1: 5, 2: 1}, subscribe=sub)
            js = decoder(cpg)
            decoded = [js(b) for b in got[1]]
            for m in decoded:
                assert list(m.leg) == ['LEG1', 'LEG2', 'LEG3', 'LEG4'] and m.header.frame_id == 'cpg'
                assert list(m.output[:3]) == [0.25, -0.5, 0.125] and m.gait == 'walk' and m.running
                assert m.header.stamp.sec == int(m.output[3])
            assert decoder(urdf)(got[2][0]).data == URDF
            print(f'\ndecoded {len(decoded)} CpgState and the URDF; channels advertised: {len(chans)}')
            return cpg['id'], urdf['id']

    async def hostile(cpg_id, urdf_id):
        rss0 = rss_kib(bridge.pid)
        outcomes = {}
        for name, data in {'not JSON': 'not json at all', 'unknown op': json.dumps({'op': 'fly'}),
                           'subscribe to no channel': json.dumps({'op': 'subscribe', 'subscriptions': [
                               {'id': 1, 'channelId': 999999}]}),
                           'client advertise (not offered)': json.dumps({'op': 'advertise', 'channels': [
                               {'id': 1, 'topic': '/kamanbare/cmd_vel', 'encoding': 'cdr',
                                'schemaName': 'geometry_msgs/msg/Twist'}]}),
                           'binary garbage': b'\x02\xff\xff\xff\xff' + b'x' * 100,
                           'oversized (32 MiB)': b'\x01' + b'x' * (32 << 20)}.items():
            try:
                async with websockets.connect(url, subprotocols=SUBS, max_size=1 << 24) as ws:
                    await ws.recv()                                   # serverInfo
                    await ws.send(data)
                    replies = []
                    try:
                        while True:
                            m = await asyncio.wait_for(ws.recv(), 1.0)
                            if isinstance(m, str) and json.loads(m).get('op') == 'status':
                                replies.append(json.loads(m)['message'][:80])
                    except asyncio.TimeoutError:
                        outcomes[name] = f'open; status: {replies}'
            except websockets.ConnectionClosed as e:
                outcomes[name] = f'closed {e.rcvd.code if e.rcvd else None}'
        print('hostile frames:', json.dumps(outcomes, indent=1))
        for name, outcome in outcomes.items():       # an error status and the connection stays, or it is closed
            if name.startswith('oversized'):
                assert outcome.startswith('closed'), (name, outcome)
            else:
                assert outcome.startswith("open; status: ['") and len(outcome) > 20, (name, outcome)
        # forty clients at once, one of them subscribed and never reading
        many = [await websockets.connect(url, subprotocols=SUBS, max_size=1 << 24) for _ in range(40)]
        sleeper = await websockets.connect(url, subprotocols=SUBS, max_size=1 << 24, max_queue=1)
        await sleeper.send(json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 5, 'channelId': cpg_id}]}))
        await asyncio.sleep(5.0)                               # about 500 messages it never reads
        rss1 = rss_kib(bridge.pid)
        # a good client is still served
        async with websockets.connect(url, subprotocols=SUBS, max_size=1 << 24) as ws:
            chans = await advertised(ws, [f'{NS}/cpg/output'])
            sub = {'op': 'subscribe', 'subscriptions': [{'id': 9, 'channelId': chans[f'{NS}/cpg/output']['id']}]}
            await ws.send(json.dumps(sub))
            got = await messages(ws, {9: 3}, subscribe=sub)
            assert decoder(chans[f'{NS}/cpg/output'])(got[9][-1]).output[0] == 0.25
        for ws in many:
            await ws.close()
        await sleeper.close()
        print(f'bridge RSS {rss0} KiB before the hostile clients, {rss1} KiB with 41 connected '
              f'(one never reading)')
        assert rss1 - rss0 < 64 * 1024, (rss0, rss1)          # bounded: far from the 500 queued messages' worth

    with Spinner(ros):
        ids = asyncio.run(client())
        asyncio.run(hostile(*ids))
    assert bridge.proc.poll() is None, 'the bridge died'
    assert bridge.stop() == 0


def angle_between(a, b) -> float:
    """Rotation angle [rad] between two unit quaternions (x, y, z, w)."""
    dot = abs(sum(x * y for x, y in zip(a, b)))
    return 2.0 * math.acos(min(1.0, dot))


@pytest.mark.graph
def test_foxglove_sees_the_robot_move_on_tf_while_it_walks(launch, ros, tmp_path):
    from geometry_msgs.msg import Twist
    from tf2_msgs.msg import TFMessage
    plan = gr.resolve(gr.load_graph(), 'walk', {'foxglove': True, 'foxglove_port': 0}, run_dir=tmp_path)
    procs = []
    for name in ('sim', 'actuators_control', 'general_control', 'state_publisher', 'foxglove_bridge'):
        spec = plan.node(name)
        procs.append(launch(spec.command(gr.executable_path(spec.package, spec.executable)), name=name))
    ros_tf = []
    ros.node.create_subscription(TFMessage, '/tf', ros_tf.append, 100)
    cmd = ros.node.create_publisher(Twist, f'{NS}/cmd_vel', 10)
    forward = Twist()
    forward.linear.x = 0.1
    ros.node.create_timer(0.2, lambda: cmd.publish(forward))
    port_file = tmp_path / 'foxglove.port'
    ros.spin_until(lambda: port_file.exists() and port_file.read_text().strip() and ros_tf, 120,
                   'the bridge to bind and /tf')
    url = f'ws://127.0.0.1:{int(port_file.read_text())}'
    leg_links = set(LINKS) - {BASE_LINK, IMU_LINK}

    async def client():
        async with websockets.connect(url, subprotocols=SUBS, max_size=1 << 24) as ws:
            await ws.recv()                                                  # serverInfo
            chans = await advertised(ws, ['/tf', '/tf_static', f'{NS}/robot_description'])
            tf, static, desc = chans['/tf'], chans['/tf_static'], chans[f'{NS}/robot_description']
            assert tf['schemaName'] == static['schemaName'] == 'tf2_msgs/msg/TFMessage'
            assert 'MSG: geometry_msgs/TransformStamped' in tf['schema']
            sub = {'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': tf['id']},
                                                        {'id': 2, 'channelId': static['id']},
                                                        {'id': 3, 'channelId': desc['id']}]}
            await ws.send(json.dumps(sub))
            got = await messages(ws, {1: 1, 2: 1, 3: 1}, subscribe=sub, timeout=60.0)
            decode = decoder(tf)
            assert decoder(desc)(got[3][0]).data == urdf_text()
            fixed = {(t.header.frame_id, t.child_frame_id) for t in decoder(static)(got[2][0]).transforms}
            assert fixed == {(BASE_LINK, IMU_LINK)}
            # /tf until its stamps span 4 s of sim time of walking
            first = {}
            last = {}
            t0 = None
            while True:
                more = await messages(ws, {1: 20}, timeout=120.0)
                for payload in more[1]:
                    for t in decode(payload).transforms:
                        stamp = t.header.stamp.sec + t.header.stamp.nanosec * 1e-9
                        t0 = stamp if t0 is None else t0
                        r, p = t.transform.rotation, t.transform.translation
                        pose = (t.header.frame_id, stamp, (p.x, p.y, p.z), (r.x, r.y, r.z, r.w))
                        first.setdefault(t.child_frame_id, pose)
                        last[t.child_frame_id] = pose
                if last and last[BASE_LINK][1] - t0 >= 4.0:
                    return first, last

    with Spinner(ros):
        first, last = asyncio.run(client())
    for p in procs:
        assert p.proc.poll() is None, f'{p.name} died'
    assert set(last) >= leg_links | {BASE_LINK, GROUND_TRUTH_FRAME}, sorted(set(last))
    assert last[BASE_LINK][0] == ODOM_FRAME and last[GROUND_TRUTH_FRAME][0] == ODOM_FRAME
    moved = {f: angle_between(first[f][3], last[f][3]) for f in leg_links}
    hips = [f'coxa1_{leg}' for leg in (1, 2, 3, 4)]
    walked = math.dist(first[BASE_LINK][2], last[BASE_LINK][2])
    truth = math.dist(first[GROUND_TRUTH_FRAME][2], last[GROUND_TRUTH_FRAME][2])
    print(f'\n/tf over {last[BASE_LINK][1] - first[BASE_LINK][1]:.1f} s of sim time: odom -> base_link moved '
          f'{walked:.3f} m (truth {truth:.3f} m); hips turned {[round(moved[h], 3) for h in hips]} rad')
    assert all(moved[h] > 0.0 for h in hips), moved                     # every hip link moves
    assert walked > 0.0 and truth > 0.0
    # the same frames on the ROS side, for RViz and the bags
    frames = {t.child_frame_id for m in ros_tf for t in m.transforms}
    assert frames >= leg_links | {BASE_LINK}


def test_the_shipped_layout_names_panels_and_topics_that_exist():
    """config/foxglove_layout.json: every panel of the layout tree is configured, and every topic it
    plots is one of the graph's (docs/interfaces.md) or /tf, /tf_static, /rosout."""
    import re
    here = pathlib.Path(__file__).resolve()
    layout = json.loads((here.parents[1] / 'config' / 'foxglove_layout.json').read_text())
    panels = []

    def walk(node):
        if isinstance(node, str):
            panels.append(node)
        else:
            walk(node['first'])
            walk(node['second'])
    walk(layout['layout'])
    assert sorted(panels) == sorted(layout['configById'])
    assert {p.split('!')[0] for p in panels} >= {'3D', 'Plot', 'StateTransitions', 'DiagnosticSummary'}
    interfaces = (here.parents[4] / 'docs' / 'interfaces.md').read_text()
    known = {'/tf', '/tf_static', '/rosout', '/diagnostics'} | {
        NS + '/' + t for t in re.findall(r'^\| `([a-z_/]+)`', interfaces, re.M)}
    used = set(re.findall(r'"(/[a-z_/]+?)(?:\.|")', json.dumps(layout)))
    assert used and used <= known, sorted(used - known)
    robot = layout['configById']['3D!robot']          # the robot model placed by the TF tree, moving with it
    assert robot['layers']['urdf']['topic'] == NS + '/robot_description'
    assert {'/tf', '/tf_static'} <= set(robot['topics']) and robot['followTf'] == BASE_LINK
    assert robot['layers']['grid']['frameId'] == ODOM_FRAME
