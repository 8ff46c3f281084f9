"""ROS-free tests of the bag encoding, checked with readers the project did not write (rosbags, mcap,
mcap_ros2), plus the command line on bad input."""

import os
import pathlib
import shutil
import subprocess
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
import yaml

from kamanbare_bag import bagformat as bf

HERE = pathlib.Path(__file__).resolve().parent
TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'
STRING = 'std_msgs/msg/String'
DEFS = bf.MsgDefinitions()


def js_bytes(i, positions=None):
    c = TS.types
    m = c[JS](header=c['std_msgs/msg/Header'](stamp=c['builtin_interfaces/msg/Time'](sec=i, nanosec=i),
                                             frame_id='base_link'),
              name=['a', 'b'], position=np.array(positions if positions is not None else [float(i), 2.0]),
              velocity=np.array([], dtype=float), effort=np.array([], dtype=float))
    return bytes(TS.serialize_cdr(m, JS))


def str_bytes(s):
    return bytes(TS.serialize_cdr(TS.types[STRING](data=s), STRING))


def make_bag(path, n=100, compression='none', **kw):
    w = bf.BagWriter(str(path), compression=compression, **kw)
    a = w.add_topic('/js', JS, DEFS.full_text(JS), [bf.qos_profile(depth=5)], 'RIHS01_' + 'a' * 64)
    b = w.add_topic('/status', STRING, DEFS.full_text(STRING),
                    [bf.qos_profile(depth=1, durability='transient_local')], 'RIHS01_' + 'b' * 64)
    for i in range(n):
        w.write(a, js_bytes(i), 1_000_000_000 + i * 10_000_000, 999_000_000 + i * 10_000_000)
        if i % 10 == 0:
            w.write(b, str_bytes(f's{i}'), 1_000_000_000 + i * 10_000_000 + 1)
    w.close()
    return w


def read_rosbags(path):
    out = []
    with Reader(str(path)) as r:
        for conn, t, raw in r.messages():
            out.append((conn.topic, t, TS.deserialize_cdr(raw, conn.msgtype)))
    return out


def read_mcap_ros2(path):
    out = []
    for f in bf.mcap_files(str(path)):
        with open(f, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                out.append((channel.topic, message.log_time, message.publish_time, decoded, channel, schema))
    return out


# --- schema text ---------------------------------------------------------------------------------

def test_schema_text_is_rosbag2_concatenation():
    text = DEFS.full_text(JS)
    share = pathlib.Path(DEFS.search_dirs[-1])
    parts = text.split('\n' + '=' * 80 + '\n')
    assert parts[0] == DEFS.text(JS)
    assert [p.split('\n', 1)[0] for p in parts[1:]] == ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    for p in parts[1:]:
        head, body = p.split('\n', 1)
        pkg, name = head[5:].split('/')
        files = [pathlib.Path(d) / pkg / 'msg' / f'{name}.msg' for d in DEFS.search_dirs]
        assert body == next(f for f in files if f.exists()).read_text()
    assert share.is_dir()


def test_schema_text_nested_types_sorted_and_once():
    text = DEFS.full_text('nav_msgs/msg/Odometry')
    heads = [line for line in text.split('\n') if line.startswith('MSG: ')]
    assert len(heads) == len(set(heads))
    # depth first with sorted dependencies, each written once
    assert heads[:3] == ['MSG: geometry_msgs/PoseWithCovariance', 'MSG: geometry_msgs/Pose',
                         'MSG: geometry_msgs/Point']
    assert 'MSG: std_msgs/Header' in heads and 'MSG: geometry_msgs/Vector3' in heads
    # an independent parser understands every part
    types = get_types_from_msg(text, 'nav_msgs/msg/Odometry')
    assert 'geometry_msgs/msg/TwistWithCovariance' in types and 'builtin_interfaces/msg/Time' in types


def test_schemas_of_any_installed_package_on_the_ament_prefixes(tmp_path, monkeypatch):
    """No list of known packages: tf2_msgs (from the environment or built beside the workspace) and a
    package that only exists on an ament prefix get their definitions the same way."""
    text = DEFS.full_text('tf2_msgs/msg/TFMessage')
    assert 'geometry_msgs/TransformStamped[] transforms' in text.split('=' * 80)[0]
    assert 'MSG: geometry_msgs/TransformStamped' in text and 'MSG: geometry_msgs/Quaternion' in text
    prefix = tmp_path / 'prefix'
    (prefix / 'share' / 'robot_msgs' / 'msg').mkdir(parents=True)
    (prefix / 'share' / 'robot_msgs' / 'msg' / 'Claw.msg').write_text('# a claw\nuint8 state\nrobot_msgs/Grip grip\n')
    (prefix / 'share' / 'robot_msgs' / 'msg' / 'Grip.msg').write_text('float64 force\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'{prefix}:{os.environ.get("AMENT_PREFIX_PATH", "")}')
    defs = bf.MsgDefinitions()
    assert defs.full_text('robot_msgs/msg/Claw') == ('# a claw\nuint8 state\nrobot_msgs/Grip grip\n\n' + '=' * 80
                                                     + '\nMSG: robot_msgs/Grip\nfloat64 force\n')


def test_unknown_definition_is_a_clear_error():
    with pytest.raises(bf.BagError, match='no .msg definition of nosuch_msgs/msg/Thing'):
        DEFS.full_text('nosuch_msgs/msg/Thing')
    with pytest.raises(bf.BagError, match='not of the form'):
        DEFS.full_text('bad name')


# --- QoS ------------------------------------------------------------------------------------------

def test_qos_yaml_roundtrip_and_infinite_durations():
    q = [bf.qos_profile(depth=7, reliability='best_effort', deadline_ns=1_500_000_000), bf.qos_profile()]
    text = bf.qos_to_yaml(q)
    back = bf.qos_from_yaml(text)
    assert back == q
    assert back[0]['deadline'] == {'sec': 1, 'nsec': 500_000_000}
    assert back[1]['lifespan'] == {'sec': 9223372036, 'nsec': 854775807}
    assert list(back[0]) == ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
                             'liveliness_lease_duration', 'avoid_ros_namespace_conventions']


def test_qos_choice_like_ros2_topic_echo():
    rel, be = bf.qos_profile(), bf.qos_profile(reliability='best_effort')
    latched = bf.qos_profile(durability='transient_local')
    assert bf.adapt_request_to_offers([rel, rel], 50)['reliability'] == 'reliable'
    assert bf.adapt_request_to_offers([rel, be], 50)['reliability'] == 'best_effort'
    assert bf.adapt_request_to_offers([latched], 50)['durability'] == 'transient_local'
    assert bf.adapt_request_to_offers([latched, rel], 50)['durability'] == 'volatile'
    assert bf.adapt_request_to_offers([], 50)['reliability'] == 'best_effort'
    assert bf.adapt_offer_to_recorded([latched], 10)['durability'] == 'transient_local'
    assert bf.adapt_offer_to_recorded([be], 10)['reliability'] == 'best_effort'
    assert bf.adapt_offer_to_recorded([bf.qos_profile(depth=300)], 10)['depth'] == 300


# --- writing and reading with other readers -----------------------------------------------------

def test_bag_is_read_by_rosbags_and_mcap_ros2(tmp_path):
    bag = tmp_path / 'run1'
    make_bag(bag, n=200, compression='zstd')
    assert sorted(os.listdir(bag)) == ['metadata.yaml', 'run1_0.mcap']
    got = read_rosbags(bag)
    js = [m for topic, _, m in got if topic == '/js']
    assert [m.position[0] for m in js] == list(range(200))
    assert [m.header.stamp.sec for m in js] == list(range(200))
    assert [m.data for topic, _, m in got if topic == '/status'] == [f's{i}' for i in range(0, 200, 10)]
    dec = read_mcap_ros2(bag)
    assert len(dec) == 220
    js2 = [d for d in dec if d[0] == '/js']
    assert [d[3].position[0] for d in js2] == list(range(200))
    assert all(d[2] == d[1] - 1_000_000 for d in js2)  # publish time = source timestamp as given
    channel, schema = js2[0][4], js2[0][5]
    assert channel.message_encoding == 'cdr' and schema.encoding == 'ros2msg' and schema.name == JS
    assert bf.qos_from_yaml(channel.metadata['offered_qos_profiles'])[0]['depth'] == 5
    assert channel.metadata['topic_type_hash'] == 'RIHS01_' + 'a' * 64
    with open(bag / 'run1_0.mcap', 'rb') as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == 220
        assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        rb = yaml.safe_load(meta['rosbag2']['serialized_metadata'])['rosbag2_bagfile_information']
        assert rb['message_count'] == 220 and rb['version'] == 9


def test_metadata_yaml_has_every_v9_field(tmp_path):
    make_bag(tmp_path / 'b', n=30)
    info = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    for key in ('version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
                'topics_with_message_count', 'compression_format', 'compression_mode', 'relative_file_paths',
                'files', 'custom_data', 'ros_distro'):
        assert key in info, key
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap' and info['message_count'] == 33
    assert info['starting_time']['nanoseconds_since_epoch'] == 1_000_000_000
    assert info['duration']['nanoseconds'] == 29 * 10_000_000
    tm = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert tm['/js']['message_count'] == 30 and tm['/status']['message_count'] == 3
    md = tm['/status']['topic_metadata']
    assert md['serialization_format'] == 'cdr' and md['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert md['type_description_hash'] == 'RIHS01_' + 'b' * 64
    assert info['files'][0]['message_count'] == 33 and info['files'][0]['path'] == 'b_0.mcap'


def test_split_by_size_and_duration(tmp_path):
    make_bag(tmp_path / 'size', n=400, max_bag_size=8000, chunk_size=2000)
    names = [os.path.basename(f) for f in bf.mcap_files(str(tmp_path / 'size'))]
    assert len(names) >= 3 and names == [f'size_{i}.mcap' for i in range(len(names))]
    assert [m.position[0] for t, _, m in read_rosbags(tmp_path / 'size') if t == '/js'] == list(range(400))
    make_bag(tmp_path / 'dur', n=100, max_bag_duration_ns=250_000_000)  # 1 s of messages -> 4 files
    info = bf.read_metadata(str(tmp_path / 'dur'))
    assert info['relative_file_paths'] == [f'dur_{i}.mcap' for i in range(4)]
    assert [f['message_count'] for f in info['files']] == [28, 27, 28, 27]
    assert len(read_mcap_ros2(tmp_path / 'dur')) == 110


@settings(max_examples=int(os.environ.get("HYPO_N", "12")), deadline=None, database=None)
@given(st.lists(st.tuples(st.sampled_from(['/a', '/b', '/c']), st.integers(0, 10**6),
                          st.lists(st.floats(allow_nan=False, width=64), max_size=20)), min_size=1, max_size=60),
       st.sampled_from(['none', 'zstd']), st.integers(300, 5000))
def test_roundtrip_any_messages(tmp_path_factory, msgs, compression, chunk_size):
    bag = tmp_path_factory.mktemp('h') / 'bag'
    w = bf.BagWriter(str(bag), compression=compression, chunk_size=chunk_size)
    tids = {}
    for k, (topic, t, pos) in enumerate(msgs):
        if topic not in tids:
            tids[topic] = w.add_topic(topic, JS, DEFS.full_text(JS), [bf.qos_profile()])
        w.write(tids[topic], js_bytes(k, pos), t, t)
        if k % 7 == 3:
            w.flush()
    w.close()
    expect = sorted(((t, k, topic, pos) for k, (topic, t, pos) in enumerate(msgs)))
    ours = list(bf.BagReader(str(bag)).messages())
    assert [(m[2], m[0]) for m in ours] == [(t, topic) for t, _, topic, _ in expect]
    assert [list(TS.deserialize_cdr(m[1], JS).position) for m in ours] == [pos for *_, pos in expect]
    theirs = read_rosbags(bag)
    assert sorted((t, m.header.stamp.sec) for _, t, m in theirs) == sorted((t, k) for t, k, _, _ in expect)


def test_reader_orders_by_log_time_across_chunks_and_files(tmp_path):
    w = bf.BagWriter(str(tmp_path / 'o'), chunk_size=200)
    a = w.add_topic('/a', STRING, DEFS.full_text(STRING), [])
    times = [50, 10, 40, 20, 30, 70, 60, 15]
    for t in times:
        w.write(a, str_bytes(str(t)), t)
    w.close()
    got = [(t, TS.deserialize_cdr(d, STRING).data) for _, d, t, _ in bf.BagReader(str(tmp_path / 'o')).messages()]
    assert got == [(t, str(t)) for t in sorted(times)]
    got = [t for _, _, t, _ in bf.BagReader(str(tmp_path / 'o')).messages(start_ns=35)]
    assert got == [40, 50, 60, 70]


# --- crash safety, reindex, bad input -------------------------------------------------------------

def test_flush_survives_a_crash_and_reindex_rebuilds(tmp_path):
    bag = tmp_path / 'crash'
    w = bf.BagWriter(str(bag), compression='zstd')
    a = w.add_topic('/js', JS, DEFS.full_text(JS), [bf.qos_profile()])
    for i in range(150):
        w.write(a, js_bytes(i), 1000 + i)
    w.flush()
    for i in range(150, 160):  # not flushed: lost in a crash
        w.write(a, js_bytes(i), 1000 + i)
    # a kill -9 now: the OS has exactly what was written so far
    crashed = tmp_path / 'copy'
    shutil.copytree(bag, crashed)
    w.close()
    with pytest.raises(bf.BagError, match='truncated') as e:
        bf.BagReader(str(crashed))
    assert str(crashed / 'crash_0.mcap') in str(e.value) and 'byte offset' in str(e.value) and 'reindex' in str(e.value)
    os.remove(crashed / 'metadata.yaml')
    meta = bf.reindex(str(crashed), log=lambda m: None)['rosbag2_bagfile_information']
    assert meta['message_count'] == 150 and meta['relative_file_paths'] == ['crash_0.mcap']
    assert [m.position[0] for _, _, m in read_rosbags(crashed)] == list(range(150))
    assert len(read_mcap_ros2(crashed)) == 150
    with open(crashed / 'crash_0.mcap', 'rb') as fh:
        assert make_reader(fh).get_summary().statistics.message_count == 150
    # reindexing an intact bag changes nothing in its files
    before = (bag / 'crash_0.mcap').read_bytes()
    assert bf.reindex(str(bag), log=lambda m: None)['rosbag2_bagfile_information']['message_count'] == 160
    assert (bag / 'crash_0.mcap').read_bytes() == before


def _largest_chunk(path):
    with open(path, 'rb') as fh:
        c = max(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_length)
        return c.chunk_start_offset, c.chunk_length


def test_corrupt_chunk_names_file_and_offset(tmp_path):
    bag = tmp_path / 'bad'
    make_bag(bag, n=50)
    f = bag / 'bad_0.mcap'
    off, length = _largest_chunk(f)
    data = bytearray(f.read_bytes())
    data[off + length // 2] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(bf.BagError) as e:
        bf.BagReader(str(bag))
    assert str(f) in str(e.value) and f'byte offset {off}' in str(e.value) and 'CRC' in str(e.value)
    with pytest.raises(bf.BagError, match='corrupt'):
        bf.reindex(str(bag), log=lambda m: None)


def test_not_mcap_and_missing_files(tmp_path):
    with pytest.raises(bf.BagError, match='no such bag directory'):
        bf.BagReader(str(tmp_path / 'nothere'))
    bag = tmp_path / 'b'
    make_bag(bag, n=5)
    (bag / 'b_0.mcap').write_bytes(b'hello, this is not an mcap file')
    with pytest.raises(bf.BagError, match=r'b_0.mcap at byte offset 0: corrupt: not an MCAP file'):
        bf.BagReader(str(bag))
    (bag / 'b_0.mcap').unlink()
    with pytest.raises(bf.BagError, match='b_0.mcap: file listed in metadata.yaml is missing'):
        bf.BagReader(str(bag))
    (bag / 'metadata.yaml').unlink()
    with pytest.raises(bf.BagError, match='metadata.yaml is missing'):
        bf.BagReader(str(bag))
    with pytest.raises(bf.BagError, match='already exists'):
        bf.BagWriter(str(bag))


def test_info_like_ros2_bag_info(tmp_path):
    make_bag(tmp_path / 'i', n=20)
    text = bf.format_info(str(tmp_path / 'i'))
    assert 'Files:             i_0.mcap' in text
    assert 'Messages:          22' in text
    assert 'Duration:          0.190000000s' in text
    assert 'Topic: /js | Type: sensor_msgs/msg/JointState | Count: 20 | Serialization Format: cdr' in text


# --- command line on bad input: one error line, exit 2, no traceback -------------------------------

def _cli(*args):
    from kamanbare_testing import child_env, executable
    return subprocess.run(executable('kamanbare_bag', 'kamanbare-bag') + list(args), capture_output=True, text=True,
                          env=child_env(), timeout=60)


def test_cli_errors_name_the_file(tmp_path):
    r = _cli('play', str(tmp_path / 'missing'))
    assert r.returncode == 2 and 'no such bag directory' in r.stderr and str(tmp_path / 'missing') in r.stderr
    assert 'Traceback' not in r.stderr + r.stdout
    bag = tmp_path / 'trunc'
    make_bag(bag, n=300)
    f = bag / 'trunc_0.mcap'
    f.write_bytes(f.read_bytes()[:9000])
    r = _cli('play', str(bag))
    assert r.returncode == 2 and str(f) in r.stderr and 'truncated' in r.stderr and 'byte offset' in r.stderr
    assert 'Traceback' not in r.stderr + r.stdout and 'Playing' not in r.stdout
    r = _cli('reindex', str(bag))
    assert r.returncode == 0, r.stderr
    r = _cli('info', str(bag))
    assert r.returncode == 0 and 'Messages:' in r.stdout


def test_cli_unknown_message_type(tmp_path):
    bag = tmp_path / 'u'
    w = bf.BagWriter(str(bag))
    t = w.add_topic('/weird', 'nosuch_msgs/msg/Thing', None, [bf.qos_profile()])
    w.write(t, b'\x00\x01\x00\x00', 1)
    w.close()
    r = _cli('play', str(bag))
    assert r.returncode == 2, r.stdout + r.stderr
    assert 'u_0.mcap' in r.stderr and '/weird' in r.stderr and 'nosuch_msgs/msg/Thing' in r.stderr
    assert 'Traceback' not in r.stderr + r.stdout and 'Playing' not in r.stdout



def test_lean_mcap_writer_indexes_statistics_and_crcs(tmp_path):
    import struct
    import zlib

    from mcap.stream_reader import StreamReader
    bag = tmp_path / 'lean'
    make_bag(bag, n=500, compression='zstd', chunk_size=4000)
    path = bag / 'lean_0.mcap'
    raw = path.read_bytes()
    with open(path, 'rb') as fh:
        reader = make_reader(fh, validate_crcs=True)
        s = reader.get_summary()
        assert s.statistics.message_count == 550 and s.statistics.chunk_count == len(s.chunk_indexes) > 10
        counts = {s.channels[c].topic: n for c, n in s.statistics.channel_message_counts.items()}
        assert counts == {'/js': 500, '/status': 50}
        assert s.statistics.message_start_time == 1_000_000_000
        assert s.statistics.message_end_time == 1_000_000_000 + 499 * 10_000_000
        # indexed, time-bounded reads (chunk indexes + message indexes)
        got = [m.log_time for _, _, m in reader.iter_messages(topics=['/js'], start_time=1_500_000_000,
                                                              end_time=2_000_000_000)]
        assert got == [1_000_000_000 + i * 10_000_000 for i in range(50, 100)]
        for ci in s.chunk_indexes:
            assert raw[ci.chunk_start_offset] == 0x06
            for cid, off in ci.message_index_offsets.items():
                assert raw[off] == 0x07 and struct.unpack_from('<H', raw, off + 9)[0] == cid
    # every record parses and every chunk CRC matches, read front to back
    assert sum(1 for _ in StreamReader(str(path), validate_crcs=True).records) > 30
    # footer: summary CRC over summary start .. footer's summary_offset_start field (MCAP spec)
    summary_start, _, crc = struct.unpack_from('<QQI', raw, len(raw) - 8 - 20)
    assert crc == zlib.crc32(raw[summary_start:len(raw) - 8 - 4])


# --- hostile bags: every problem one line naming the file, exit 2, no traceback ----------------------

def _info(bag, capsys):
    """``kamanbare-bag info`` in this process: (exit code, stdout, stderr)."""
    from kamanbare_bag import cli
    code = cli.main(['info', str(bag)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _meta_edit(bag, fn):
    p = bag / 'metadata.yaml'
    data = yaml.safe_load(p.read_text())
    fn(data['rosbag2_bagfile_information'])
    p.write_text(yaml.safe_dump(data, sort_keys=False))


HOSTILE_METADATA = {
    'version 99': lambda i: i.update(version=99),
    'version 0': lambda i: i.update(version=0),
    'version "9"': lambda i: i.update(version='9'),
    'message_count -5': lambda i: i.update(message_count=-5),
    'message_count 1e3': lambda i: i.update(message_count=1000.0),
    'topic count -1': lambda i: i['topics_with_message_count'][0].update(message_count=-1),
    'file count -7': lambda i: i['files'][0].update(message_count=-7),
    'duration -1': lambda i: i.update(duration={'nanoseconds': -1}),
    'start 2^70': lambda i: i.update(starting_time={'nanoseconds_since_epoch': 2 ** 70}),
    'absolute path': lambda i: i.update(relative_file_paths=['/etc/passwd']),
    'dot-dot path': lambda i: i.update(relative_file_paths=['../outside_0.mcap']),
    'nested dot-dot': lambda i: i.update(relative_file_paths=['sub/../../outside_0.mcap']),
    'path not a string': lambda i: i.update(relative_file_paths=[7]),
    'paths not a list': lambda i: i.update(relative_file_paths='h_0.mcap'),
    'file twice': lambda i: i.update(relative_file_paths=['h_0.mcap', 'h_0.mcap']),
    'topics not a list': lambda i: i.update(topics_with_message_count={'a': 1}),
    'topic without name': lambda i: i['topics_with_message_count'][0]['topic_metadata'].pop('name'),
    'storage sqlite3': lambda i: i.update(storage_identifier='sqlite3'),
    'count mismatch': lambda i: i.update(message_count=i['message_count'] + 1),
}


@pytest.mark.parametrize('case', sorted(HOSTILE_METADATA))
def test_hostile_metadata_one_line_error(tmp_path, capsys, case):
    bag = tmp_path / 'h'
    make_bag(bag, n=30)
    capsys.readouterr()
    _meta_edit(bag, HOSTILE_METADATA[case])
    code, out, err = _info(bag, capsys)
    assert code == 2 and out == '', (case, out)
    assert err.count('\n') == 1 and err.startswith('kamanbare-bag: error: ') and 'metadata.yaml' in err, err
    if case != 'count mismatch':            # play reads on (a bag being recorded may be ahead of its metadata)
        with pytest.raises(bf.BagError):
            bf.BagReader(str(bag))


def test_metadata_offsets_are_named(tmp_path, capsys):
    bag = tmp_path / 'h'
    make_bag(bag, n=5)
    _meta_edit(bag, lambda i: i.update(message_count=-5))
    text = (bag / 'metadata.yaml').read_bytes()
    code, _out, err = _info(bag, capsys)
    off = text.index(b'-5')
    assert code == 2 and f'at byte offset {off}: message_count: -5 is negative' in err, err
    _meta_edit(bag, lambda i: i.update(message_count=5, version=99))
    code, _out, err = _info(bag, capsys)
    assert 'version: 99 is not supported' in err and 'byte offset' in err


def test_non_utf8_huge_and_broken_metadata(tmp_path, capsys):
    bag = tmp_path / 'h'
    make_bag(bag, n=5)
    p = bag / 'metadata.yaml'
    good = p.read_bytes()
    p.write_bytes(good[:40] + b'\xff\xfe' + good[40:])
    code, _out, err = _info(bag, capsys)
    assert code == 2 and 'not UTF-8' in err and 'byte offset 40' in err and str(p) in err
    with open(p, 'wb') as fh:                 # 50 MB (sparse): refused by its size, without reading it
        fh.truncate(50 << 20)
    code, _out, err = _info(bag, capsys)
    assert code == 2 and f'larger than {bf.MAX_METADATA_BYTES} bytes' in err
    p.write_bytes(b'rosbag2_bagfile_information: {version: 9, [unclosed\n')
    code, _out, err = _info(bag, capsys)
    assert code == 2 and 'not valid YAML' in err and 'byte offset' in err
    p.write_bytes(b'- just a list\n')
    code, _out, err = _info(bag, capsys)
    assert code == 2 and 'no rosbag2_bagfile_information' in err
    # a billion-laughs alias bomb stays a small document for the safe loader: refused quickly by the schema
    bomb = b'a: &a ["x","x","x","x","x","x","x","x","x"]\n'
    for k in 'bcdefghij':
        prev = chr(ord(k) - 1)
        bomb += f'{k}: &{k} [*{prev},*{prev},*{prev},*{prev},*{prev},*{prev},*{prev},*{prev},*{prev}]\n'.encode()
    p.write_bytes(bomb + b'rosbag2_bagfile_information: *j\n')
    code, _out, err = _info(bag, capsys)
    assert code == 2 and err.count('\n') == 1


def test_metadata_at_the_size_limit(tmp_path, capsys):
    """The slowest metadata.yaml the limit lets through (many small keys): refused, its time printed."""
    import time
    bag = tmp_path / 'h'
    make_bag(bag, n=5)
    lines, n = ['rosbag2_bagfile_information:\n'], 0
    size = len(lines[0])
    while size < bf.MAX_METADATA_BYTES - 32:
        lines.append(f'  k{n}: {n}\n')
        size += len(lines[-1])
        n += 1
    (bag / 'metadata.yaml').write_text(''.join(lines))
    t0 = time.perf_counter()
    code, _out, err = _info(bag, capsys)
    spent = time.perf_counter() - t0                  # reported, not asserted (machine load)
    assert code == 2 and 'version' in err and err.count('\n') == 1
    print(f'\nbag metadata: {size} bytes of {n} keys refused in {spent:.2f} s (limit {bf.MAX_METADATA_BYTES} bytes)')


def test_symlink_out_of_the_bag_refused(tmp_path, capsys):
    bag = tmp_path / 'h'
    make_bag(bag, n=5)
    outside = tmp_path / 'outside.mcap'
    shutil.copy(bag / 'h_0.mcap', outside)
    (bag / 'h_0.mcap').unlink()
    os.symlink(outside, bag / 'h_0.mcap')
    code, _out, err = _info(bag, capsys)
    assert code == 2 and 'outside the bag directory' in err
    with pytest.raises(bf.BagError, match='outside the bag directory'):
        bf.reindex(str(bag), log=lambda m: None)


def _footer_at(data):
    return len(data) - 8 - bf.FOOTER_SIZE


def _put_u64(d, at, value):
    d[at:at + 8] = value.to_bytes(8, 'little')


MCAP_CORRUPTIONS = {
    'footer length 2^62': lambda d: _put_u64(d, _footer_at(d) + 1, 2 ** 62),
    'summary start past the end': lambda d: _put_u64(d, _footer_at(d) + 9, len(d) * 2),
    'summary offset start past the end': lambda d: _put_u64(d, _footer_at(d) + 17, len(d) + 5),
    'summary crc': lambda d: d.__setitem__(_footer_at(d) + 25, d[_footer_at(d) + 25] ^ 1),
    'closing magic': lambda d: d.__setitem__(len(d) - 1, 0),
    'opening magic': lambda d: d.__setitem__(1, 0),
    'header length huge': lambda d: _put_u64(d, 9, 2 ** 62),
}


@pytest.mark.parametrize('case', sorted(MCAP_CORRUPTIONS))
def test_mcap_corruptions_fail_info(tmp_path, capsys, case):
    bag = tmp_path / 'c'
    make_bag(bag, n=40)
    f = bag / 'c_0.mcap'
    data = bytearray(f.read_bytes())
    MCAP_CORRUPTIONS[case](data)
    f.write_bytes(bytes(data))
    capsys.readouterr()
    code, out, err = _info(bag, capsys)
    assert code == 2 and out == '' and str(f) in err and 'byte offset' in err and err.count('\n') == 1, (case, err)


def test_every_single_byte_flip_is_detected(tmp_path, capsys):
    """Flip one bit at 300 seeded offsets of a complete file (header, chunks, indexes, summary, footer):
    info never exits 0, never raises, and names the file."""
    import random
    bag = tmp_path / 'f'
    make_bag(bag, n=60, compression='zstd')
    f = bag / 'f_0.mcap'
    good = f.read_bytes()
    rng = random.Random(15)
    offsets = sorted(rng.sample(range(len(good)), min(300, len(good))))
    tried = detected = crashes = 0
    for off in offsets:
        data = bytearray(good)
        data[off] ^= 1 << rng.randrange(8)
        f.write_bytes(bytes(data))
        tried += 1
        try:
            code, _out, err = _info(bag, capsys)
        except Exception:  # noqa: BLE001 - counted: must stay 0
            crashes += 1
            continue
        detected += code == 2 and str(f) in err
    print(f'\nbag info: {tried} one-bit corruptions of a {len(good)}-byte MCAP file, {detected} detected '
          f'(exit 2, file named), crashes {crashes}')
    assert crashes == 0 and detected == tried


def test_truncations_fail_info_but_reindex_recovers(tmp_path, capsys):
    bag = tmp_path / 't'
    make_bag(bag, n=200)
    f = bag / 't_0.mcap'
    good = f.read_bytes()
    for cut in (len(good) - 1, len(good) - 30, len(good) // 2, 20):
        f.write_bytes(good[:cut])
        code, _out, err = _info(bag, capsys)
        assert code == 2 and str(f) in err and 'byte offset' in err
    f.write_bytes(good[:len(good) // 2])
    bf.reindex(str(bag), log=lambda m: None)
    code, out, _err = _info(bag, capsys)
    assert code == 0 and 'Messages:' in out
    assert not any(p.name.endswith('.tmp') for p in bag.iterdir())


def test_reindex_in_place_is_atomic_on_a_write_error(tmp_path):
    """A rewrite that fails (file size limit in a child process) leaves the file as it was, no .tmp."""
    bag = tmp_path / 'r'
    make_bag(bag, n=400)
    f = bag / 'r_0.mcap'
    cut = f.read_bytes()[:f.stat().st_size // 2]
    f.write_bytes(cut)
    code = f'''
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))
from kamanbare_bag import bagformat as bf
try:
    bf.reindex({str(bag)!r}, log=lambda m: None)
except bf.BagError as e:
    print(e); sys.exit(2)
'''
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'cannot rewrite' in r.stdout and 'unchanged' in r.stdout, r.stdout + r.stderr
    assert 'Traceback' not in r.stderr
    assert f.read_bytes() == cut
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'r_0.mcap']
    bf.reindex(str(bag), log=lambda m: None)                # with room it works, in place
    assert bf.BagReader(str(bag)).message_count > 0


WRITER_CHILD = '''
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
from kamanbare_bag import bagformat as bf
w = bf.BagWriter({bag!r})
t = w.add_topic('/s', 'std_msgs/msg/String', 'string data', [bf.qos_profile()])
flushed = 0
try:
    for i in range(100000):
        w.write(t, b'\\x00\\x01\\x00\\x00\\x05\\x00\\x00\\x00hello\\x00\\x00\\x00' + bytes(200), 1000 + i)
        if i % 50 == 49:
            w.flush()
            flushed = i + 1
    w.close()
except bf.BagError as e:
    print(f'flushed={{flushed}}')
    print(e)
    sys.exit(2)
'''


@pytest.mark.parametrize('limit', [30000, 100000, 254321])
def test_full_disk_names_the_file_and_keeps_the_flushed_messages(tmp_path, limit):
    """ENOSPC simulated by a file size limit (RLIMIT_FSIZE in a child): the error names the file, and
    the bag stays readable with every message flushed before the error."""
    bag = tmp_path / 'full'
    r = subprocess.run([sys.executable, '-c', WRITER_CHILD.format(limit=limit, bag=str(bag))],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stdout + r.stderr
    flushed = int(r.stdout.splitlines()[0].split('=')[1])
    msg = r.stdout.splitlines()[1]
    assert str(bag / 'full_0.mcap') in msg and 'cannot write' in msg and 'File too large' in msg, msg
    reader = bf.BagReader(str(bag))                          # readable as it is, no reindex needed
    assert reader.message_count == flushed > 0
    assert bf.read_metadata(str(bag))['message_count'] == flushed
    assert len(list(reader.messages())) == flushed
    print(f'\nbag full disk (file size limit {limit} B): error names {bag.name}/full_0.mcap, '
          f'{flushed} flushed messages readable, lost only the unflushed ones')


def test_hostile_bag_inputs_counted(tmp_path, capsys):
    """All the hostile metadata and MCAP cases above in one pass, through info and the reader play uses."""
    tried = refused = crashes = 0
    for i, (name, edit) in enumerate(sorted(HOSTILE_METADATA.items()) + sorted(MCAP_CORRUPTIONS.items())):
        bag = tmp_path / f'b{i}'
        make_bag(bag, n=20)
        if name in HOSTILE_METADATA:
            _meta_edit(bag, edit)
        else:
            f = bag / f'b{i}_0.mcap'
            data = bytearray(f.read_bytes())
            edit(data)
            f.write_bytes(bytes(data))
        capsys.readouterr()
        tried += 1
        try:
            code, _out, err = _info(bag, capsys)
        except Exception:  # noqa: BLE001 - counted: must stay 0
            crashes += 1
            continue
        refused += code == 2 and err.count('\n') == 1
    print(f'\nbag hostile inputs: {tried} bad metadata/MCAP files tried with info, {refused} refused with one line, '
          f'crashes {crashes}')
    assert refused == tried and crashes == 0


def test_cli_play_and_info_never_open_files_outside_the_bag(tmp_path):
    bag = tmp_path / 'p'
    make_bag(bag, n=5)
    _meta_edit(bag, lambda i: i.update(relative_file_paths=['/etc/passwd']))
    for cmd in ('info', 'play'):
        r = _cli(cmd, str(bag))
        assert r.returncode == 2 and 'leaves the bag directory' in r.stderr, r.stderr
        assert r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr + r.stdout and 'root:' not in r.stdout


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_random_mutations_never_pass_info_or_crash(tmp_path, capsys, compression):
    """Seeded garbage: overwritten runs, truncations, planted 2^62 / 2^64-1 lengths, deleted runs."""
    import random
    bag = tmp_path / 'm'
    make_bag(bag, n=80, compression=compression)
    f = bag / 'm_0.mcap'
    good = f.read_bytes()
    rng = random.Random(150)
    tried = detected = crashes = 0
    for _ in range(400):
        data = bytearray(good)
        op = rng.randrange(4)
        i = rng.randrange(len(data) - 8)
        if op == 0:
            n = rng.randrange(1, 16)
            data[i:i + n] = bytes(rng.randrange(256) for _ in range(n))
        elif op == 1:
            data = data[:i]
        elif op == 2:
            data[i:i + 8] = rng.choice([2 ** 62, 2 ** 64 - 1, 0, len(good)]).to_bytes(8, 'little')
        else:
            del data[i:i + rng.randrange(1, 50)]
        if bytes(data) == good:
            continue
        f.write_bytes(bytes(data))
        tried += 1
        try:
            code, _out, err = _info(bag, capsys)
            try:
                list(bf.BagReader(str(bag)).messages())     # what play reads
            except bf.BagError:
                pass
        except Exception:  # noqa: BLE001 - counted: must stay 0
            crashes += 1
            continue
        detected += code == 2 and str(f) in err and err.count('\n') == 1
    print(f'\nbag info ({compression}): {tried} random corruptions, {detected} refused with one line, '
          f'crashes {crashes}')
    assert crashes == 0 and detected == tried


_yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-2 ** 70, max_value=2 ** 70) | st.floats() |
    st.text(max_size=12) | st.sampled_from(['/etc/passwd', '../x_0.mcap', 'h_0.mcap', 'mcap', 9, 99, -5]),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
    max_leaves=25)
_fields = st.sampled_from(['version', 'storage_identifier', 'message_count', 'starting_time', 'duration',
                           'relative_file_paths', 'topics_with_message_count', 'files'])


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_fields, _yaml_values, max_size=8))
def test_fuzz_metadata_fields_refused_or_valid(tmp_path_factory, changes):
    """Random values in every field the tools read: a BagError or a valid result, never anything else."""
    bag = tmp_path_factory.mktemp('fz') / 'h'
    make_bag(bag, n=3)
    _meta_edit(bag, lambda i: i.update(changes))
    try:
        info = bf.read_metadata(str(bag))
    except bf.BagError as e:
        assert str(bag / 'metadata.yaml') in str(e)
        return
    assert info['version'] in range(1, 10) and info['message_count'] >= 0
    for rel in info['relative_file_paths']:
        assert os.path.realpath(os.path.join(bag, rel)).startswith(os.path.realpath(bag) + os.sep)


def test_a_recorder_killed_and_restarted_continues_the_bag_in_a_new_file(tmp_path):
    """kill -9 after a flush: the restarted writer (append) reindexes the cut file and adds a new one; the
    bag reads back whole except the messages after the last flush (the gap)."""
    bag = tmp_path / 'bag'
    pid = os.fork()
    if pid == 0:                                          # the recorder that gets killed
        try:
            w = bf.BagWriter(str(bag))
            a = w.add_topic('/js', JS, DEFS.full_text(JS), [bf.qos_profile(depth=5)])
            for i in range(50):
                w.write(a, js_bytes(i), 1_000_000_000 + i * 10_000_000)
            w.flush()
            for i in range(50, 60):                       # written, never flushed: the gap
                w.write(a, js_bytes(i), 1_000_000_000 + i * 10_000_000)
            w._stream.flush()
        finally:
            os._exit(0)
    os.waitpid(pid, 0)
    partial = bf.BagReader(str(bag), partial=True)
    assert partial.message_count == 50 and len(partial.partial) == 1
    with pytest.raises(bf.BagError, match='truncated'):
        bf.BagReader(str(bag))
    w = bf.BagWriter(str(bag), append=True)
    a = w.add_topic('/js', JS, DEFS.full_text(JS), [bf.qos_profile(depth=5)])
    for i in range(70, 100):
        w.write(a, js_bytes(i), 1_000_000_000 + i * 10_000_000)
    w.close()
    assert w.message_count == 80
    r = bf.verify_bag(str(bag))
    assert r.message_count == 80 and [os.path.basename(fs.path) for fs in r.scans] == ['bag_0.mcap', 'bag_1.mcap']
    times = [t for _, _, t, _ in r.messages()]
    assert times == sorted(times) and len(times) == 80
    assert [len(m) for m in (read_rosbags(bag),)] == [80]          # another reader agrees
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 80 and meta['topics_with_message_count'][0]['message_count'] == 80
    with pytest.raises(bf.BagError, match='exists'):
        bf.BagWriter(str(bag))                             # without append an existing bag is never touched


LIMITED_WRITER = r'''
import resource, signal, sys
from kamanbare_bag import bagformat as bf
sys.path.insert(0, sys.argv[3])
from test_bagformat import DEFS, JS, js_bytes
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # a write past the limit fails with EFBIG instead
limit = int(sys.argv[2])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
w = bf.BagWriter(sys.argv[1])
a = w.add_topic('/js', JS, DEFS.full_text(JS), [])
try:
    for i in range(60):
        w.write(a, js_bytes(i), 1_000_000_000 + i * 10_000_000)
        if i % 20 == 19:
            w.flush()
except bf.BagError as e:
    print(e)
'''


def test_a_write_limit_right_after_a_flush_cuts_back_to_the_flush_before(tmp_path):
    """The closing records need a few dozen bytes after the last flushed chunk; when the limit (a full
    disk, a file size limit) falls right after that flush, the file is cut back to the flush before
    and stays readable with what that flush had."""
    free = tmp_path / 'free'
    w = bf.BagWriter(str(free))
    a = w.add_topic('/js', JS, DEFS.full_text(JS), [])
    flushed = []
    for i in range(40):
        w.write(a, js_bytes(i), 1_000_000_000 + i * 10_000_000)
        if i % 20 == 19:
            w.flush()
            flushed.append(w._good_pos)
    w.close()
    # the same writes with the file limit 5 bytes past the second flush: it fits, the closing records do not
    bag = tmp_path / 'limited'
    out = subprocess.run([sys.executable, '-c', LIMITED_WRITER, str(bag), str(flushed[1] + 5),
                          str(pathlib.Path(__file__).parent)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert 'cannot write' in out.stdout and 'kept the 20 messages' in out.stdout and 'readable' in out.stdout, \
        out.stdout
    reader = bf.BagReader(str(bag))                    # readable as left, without reindex
    assert reader.message_count == 20
    assert bf.read_metadata(str(bag))['message_count'] == 20
    assert os.path.getsize(bag / 'limited_0.mcap') <= flushed[1] + 5
