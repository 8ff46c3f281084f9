"""Recorder and player as real processes: a real publisher, ``bag record``, then the bag read by
rosbags and mcap_ros2; kill -9 then reindex; ``bag play`` into a subscriber (timing, contents,
remap, /clock, pause service, start offset, loop)."""

import os
import pathlib
import signal
import subprocess
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from kamanbare_bag import bagformat as bf
from kamanbare_testing import executable, wait_for

HERE = pathlib.Path(__file__).resolve().parent
BAG = executable('kamanbare_bag', 'kamanbare-bag')

TS = get_typestore(Stores.ROS2_JAZZY)
TALKER = [sys.executable, str(HERE / 'talker.py')]
JS = 'sensor_msgs/msg/JointState'


def on_disk(bag) -> int:
    """Messages in the bag's files as far as written to disk (complete chunks), while recording."""
    return sum(bf.flushed_counts(str(bag)).values())


def check_joint_state(m, i):
    assert m.header.stamp.sec == i and m.header.stamp.nanosec == i and m.header.frame_id == 'base_link'
    assert list(m.name) == [f'j{k}' for k in range(16)]
    assert list(m.position) == [float(i)] + [0.5] * 15
    assert list(m.velocity) == [1.0] * 16 and list(m.effort) == [-0.25] * 16


def rosbags_messages(bag):
    out = {}
    with Reader(str(bag)) as r:
        for conn, t, raw in r.messages():
            out.setdefault(conn.topic, []).append((t, TS.deserialize_cdr(raw, conn.msgtype)))
    return out


def mcap_ros2_messages(bag):
    out = {}
    for f in bf.mcap_files(str(bag)):
        with open(f, 'rb') as fh:
            for _s, ch, msg, dec in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                out.setdefault(ch.topic, []).append((msg.log_time, msg.publish_time, dec))
    return out


def test_record_all_topics_read_back_by_rosbags_and_mcap_ros2(launch, tmp_path):
    bag = tmp_path / 'run'
    rec = launch(BAG + ['record', '-a', '-x', '^/(rosout|parameter_events)$',
                                                           '-o', str(bag), '--compression', 'zstd'], name='rec')
    wait_for(lambda: 'Recording to' in rec.output(), 30, 'the recorder to start')
    talker = launch(TALKER + ['--count', '400', '--rate', '400', '--latched', '--late-topic', 'late',
                              '--late-after', '0.5'], name='talker')
    wait_for(lambda: 'PUBLISHED /late 5' in talker.output(), 40, 'the talker to finish')
    wait_for(lambda: "Subscribed to topic '/late'" in rec.output(), 10, 'the late topic')
    wait_for(lambda: on_disk(bag) >= 406, 30, 'every message flushed to the bag')
    assert rec.stop() == 0
    out = rec.output()
    assert 'Recorded 406 messages on 3 topics' in out, out
    assert 'Traceback' not in out
    got = rosbags_messages(bag)
    assert sorted(got) == ['/js', '/late', '/status']
    assert len(got['/js']) == 400
    for i, (_t, m) in enumerate(got['/js']):
        check_joint_state(m, i)
    assert [m.data for _, m in got['/status']] == ['latched hello']
    assert [m.data for _, m in got['/late']] == [f'late {i}' for i in range(5)]
    dec = mcap_ros2_messages(bag)
    assert {k: len(v) for k, v in dec.items()} == {'/js': 400, '/status': 1, '/late': 5}
    for i, (log_t, pub_t, m) in enumerate(dec['/js']):
        check_joint_state(m, i)
        assert 0 < pub_t <= log_t < pub_t + 1_000_000_000  # source timestamp, then receive time
    info = bf.read_metadata(str(bag))
    tm = {t['topic_metadata']['name']: t['topic_metadata'] for t in info['topics_with_message_count']}
    assert tm['/status']['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert tm['/js']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert tm['/js']['type_description_hash'].startswith('RIHS01_')
    assert info['message_count'] == 406


def test_kill9_keeps_flushed_messages_and_reindex_rebuilds(launch, tmp_path):
    bag = tmp_path / 'crash'
    rec = launch(BAG + ['record', '/js', '-o', str(bag), '--ros-args', '-p',
                                                           'flush_interval:=0.2'], name='rec')
    wait_for(lambda: 'flush every 0.2 s' in rec.output(), 30, 'the recorder to start')
    talker = launch(TALKER + ['--count', '1000', '--rate', '1000'], name='talker')
    wait_for(lambda: 'PUBLISHED /js 1000' in talker.output(), 40, 'the talker to finish')
    wait_for(lambda: on_disk(bag) >= 1000, 30, 'every message flushed to the bag')
    os.kill(rec.pid, signal.SIGKILL)
    rec.proc.wait(10)
    r = subprocess.run(BAG + ['play', str(bag)],
                                     capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'truncated' in r.stderr and 'reindex' in r.stderr, r.stderr
    r = subprocess.run(BAG + ['reindex', str(bag)],
                                     capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'Reindexed' in r.stdout and '1000 messages' in r.stdout, r.stdout
    got = rosbags_messages(bag)
    assert len(got['/js']) == 1000
    for i, (_t, m) in enumerate(got['/js']):
        check_joint_state(m, i)
    assert len(mcap_ros2_messages(bag)['/js']) == 1000


def test_sigterm_split_by_size(launch, tmp_path):
    bag = tmp_path / 'split'
    rec = launch(BAG + ['record', '--regex', '^/js$', '-o', str(bag),
                                                           '--max-bag-size', '60000', '--chunk-size', '20000'],
                 name='rec')
    wait_for(lambda: 'Recording to' in rec.output(), 30, 'the recorder to start')
    talker = launch(TALKER + ['--count', '600', '--rate', '1000'], name='talker')
    wait_for(lambda: 'PUBLISHED /js 600' in talker.output(), 40, 'the talker to finish')
    wait_for(lambda: on_disk(bag) >= 600, 30, 'every message flushed to the bag')
    rec.proc.send_signal(signal.SIGTERM)
    assert rec.proc.wait(15) == 0
    files = bf.mcap_files(str(bag))
    assert len(files) >= 3 and [os.path.basename(f) for f in files] == [f'split_{i}.mcap' for i in range(len(files))]
    got = rosbags_messages(bag)
    assert [m.position[0] for _, m in got['/js']] == [float(i) for i in range(600)]


# --- play --------------------------------------------------------------------------------------

def js_bytes(i):
    c = TS.types
    m = c[JS](header=c['std_msgs/msg/Header'](stamp=c['builtin_interfaces/msg/Time'](sec=i, nanosec=0),
                                             frame_id='f'),
              name=['a'], position=np.array([float(i)]), velocity=np.array([], dtype=float),
              effort=np.array([], dtype=float))
    return bytes(TS.serialize_cdr(m, JS))


T0 = 1_700_000_000_000_000_000


def make_play_bag(path, times_ms):
    defs = bf.MsgDefinitions()
    w = bf.BagWriter(str(path))
    a = w.add_topic('/js', JS, defs.full_text(JS), [bf.qos_profile(depth=10)])
    b = w.add_topic('/other', 'std_msgs/msg/String', defs.full_text('std_msgs/msg/String'), [bf.qos_profile()])
    for i, t in enumerate(times_ms):
        w.write(a, js_bytes(i), T0 + int(t * 1e6))
    w.write(b, bytes(TS.serialize_cdr(TS.types['std_msgs/msg/String'](data='x'), 'std_msgs/msg/String')), T0)
    w.close()
    return [js_bytes(i) for i in range(len(times_ms))]


def _subscribe(ros, topic, depth=1000):
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    got = []
    ros.node.create_subscription(JointState, topic, lambda m, info: got.append((m, info['received_timestamp'])),
                                 QoSProfile(depth=depth), raw=True)
    return got


def _timing_ok(times, recv_ns):
    """Receive times against the bag's schedule at rate 2, after removing the median latency."""
    expect = (np.array(times) - times[0]) * 1e6 / 2
    err_ms = ((np.array(recv_ns, dtype=np.int64) - recv_ns[0]) - expect) / 1e6
    err_ms -= np.median(err_ms)
    gap = (recv_ns[30] - recv_ns[29]) / 1e6  # 320 ms of bag time at rate 2
    ok = np.percentile(np.abs(err_ms), 90) < 20.0 and 135 < gap < 205
    return ok, f'p90 {np.percentile(np.abs(err_ms), 90):.1f} ms, gap {gap:.1f} ms'


def test_play_timing_contents_remap_and_clock(launch, ros, tmp_path):
    """Contents are checked on every play. Timing is end-to-end (DDS receive times in this
    process): a loaded 2-core machine sometimes stalls a process for ~300 ms, so the timing check
    may take up to 3 plays; timing ignored, or the rate ignored, fails all of them by far."""
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    times = [i * 20 for i in range(30)] + [900 + i * 20 for i in range(30)]  # a 320 ms gap in the middle
    sent = make_play_bag(tmp_path / 'p', times)
    got = _subscribe(ros, '/replayed')
    reports = []
    clock_sub = None
    for attempt in range(3):
        got.clear()
        # a subscription of its own for each play: the last /clock of the play before may still be queued
        if clock_sub is not None:
            ros.node.destroy_subscription(clock_sub)
        clocks = []
        clock_sub = ros.node.create_subscription(
            Clock, '/clock', lambda m, c=clocks: c.append(m.clock.sec * 10**9 + m.clock.nanosec), QoSProfile(depth=100))
        player = launch(BAG + ['play', str(tmp_path / 'p'), '--rate', '2',
                                                                  '--topics', '/js', '--remap', '/js:=/replayed',
                                                                  '--clock', '50', '--wait-for-subscribers', '20'],
                        name=f'play{attempt}')
        ros.spin_until(lambda: len(got) >= 60, 40, '60 replayed messages')
        assert player.proc.wait(20) == 0
        assert [g[0] for g in got] == sent  # byte for byte, in order
        assert 'Played 60 messages' in player.output()
        ros.spin_until(lambda c=clocks: len(c) >= 20, 10, '20 /clock messages')
        assert len(clocks) >= 20 and clocks == sorted(clocks)
        assert T0 <= clocks[0] and clocks[-1] <= T0 + times[-1] * 10**6 + 50 * 10**6
        ok, report = _timing_ok(times, [g[1] for g in got])
        reports.append(report)
        if ok:
            break
    assert ok, reports


def test_play_pause_service_start_offset_and_loop(launch, ros, tmp_path):
    from std_srvs.srv import SetBool
    sent = make_play_bag(tmp_path / 'q', [i * 10 for i in range(20)])
    got = _subscribe(ros, '/js')
    player = launch(BAG + ['play', str(tmp_path / 'q'), '--start-paused',
                                                              '--start-offset', '0.1', '--loop', '--topics', '/js'],
                    name='play')
    client = ros.node.create_client(SetBool, '/kamanbare_bag_player/set_paused')
    ros.spin_until(lambda: client.service_is_ready(), 30, 'the pause service')
    ros.spin_for(1.0)
    assert got == []  # paused
    req = SetBool.Request()
    req.data = False
    assert ros.call(client, req).success
    ros.spin_until(lambda: len(got) >= 25, 20, 'looped messages')
    req.data = True
    assert ros.call(client, req).success
    ros.spin_for(0.3)
    n = len(got)
    ros.spin_for(0.5)
    assert len(got) == n  # paused again
    data = [g[0] for g in got]
    # start offset 0.1 s skips messages 0..9; the loop starts again at 10
    assert data[:10] == sent[10:20] and data[10:20] == sent[10:20]
    player.proc.send_signal(signal.SIGINT)
    assert player.proc.wait(15) == 0
    assert 'Traceback' not in player.output()


def test_play_keeps_recorded_qos(launch, ros, tmp_path):
    """A best-effort recorded topic is replayed best effort (a reliable subscriber then gets nothing),
    a reliable one reliable."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    bag = tmp_path / 'be'
    defs = bf.MsgDefinitions()
    w = bf.BagWriter(str(bag))
    a = w.add_topic('/be', JS, defs.full_text(JS), [bf.qos_profile(reliability='best_effort')])
    for i in range(40):
        w.write(a, js_bytes(i), T0 + i * 10_000_000)
    w.close()
    reliable, best = [], []
    ros.node.create_subscription(JointState, '/be', lambda m: reliable.append(m), QoSProfile(depth=100))
    ros.node.create_subscription(JointState, '/be', lambda m: best.append(m),
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    player = launch(BAG + ['play', str(bag), '--wait-for-subscribers', '20',
                                                              '--delay', '0.3'], name='play')
    ros.spin_until(lambda: player.proc.poll() is not None, 30, 'the player to finish')
    ros.spin_until(lambda: len(best) >= 40, 10, 'the 40 best-effort messages')
    assert player.proc.returncode == 0
    assert len(best) == 40 and reliable == []


def _file_size_limit(limit):
    def pre():
        import resource
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # EFBIG instead of a kill, like ENOSPC
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def test_recorder_on_a_full_disk_names_the_file_and_keeps_the_bag_readable(launch, tmp_path):
    """A full disk, simulated by a file size limit on the recorder process (RLIMIT_FSIZE)."""
    bag = tmp_path / 'full'
    rec = launch(BAG + ['record', '/js', '-o', str(bag), '--ros-args', '-p',
                                                           'flush_interval:=0.2'],
                 name='rec', preexec_fn=_file_size_limit(150_000))
    wait_for(lambda: 'flush every 0.2 s' in rec.output(), 30, 'the recorder to start')
    # the talker goes on until the recorder has filled its limit, however slowly a loaded machine delivers
    talker = launch(TALKER + ['--count', '1000000', '--rate', '500'], name='talker')
    wait_for(lambda: rec.proc.poll() is not None, 180, 'the recorder to stop on the write error')
    out = rec.output()
    assert rec.proc.returncode == 2, out
    assert f'{bag}/full_0.mcap' in out and 'cannot write' in out and 'Traceback' not in out, out
    talker.stop()
    reader = bf.BagReader(str(bag))                        # readable as left, without reindex
    kept = reader.message_count
    assert kept > 0 and bf.read_metadata(str(bag))['message_count'] == kept
    got = rosbags_messages(bag)['/js']
    assert len(got) == kept
    for i, (_t, m) in enumerate(got):
        check_joint_state(m, i)
    print(f'\nrecorder full disk (150 kB file limit): stopped with the file named, {kept} messages readable')
