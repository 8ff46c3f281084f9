"""rosbag2-compatible MCAP bag directories, without ROS.

Everything here works on plain Python data: serialized CDR bytes, topic names, type names and QoS
profiles as dicts. The record/play nodes are thin rclpy glue over it.

* ``MsgDefinitions``: the ``ros2msg`` schema text rosbag2 writes (root .msg, then each dependency
  after a line of 80 ``=`` and ``MSG: pkg/Type``, depth first, names sorted).
* QoS profiles as rosbag2 metadata version 9 dicts, to and from YAML.
* ``BagWriter``: a bag directory ``<dir>/<dirname>_<N>.mcap`` + ``metadata.yaml``, written with the
  ``mcap`` library, with time-based chunk flushes (crash safety) and splitting by size/duration.
* ``scan_mcap`` / ``BagReader``: a strict reader of our own that names the file and byte offset of
  every problem, and streams messages in log-time order across chunks and split files.
* ``reindex``: rebuild metadata.yaml, and the summary of a truncated file, from what is on disk.
"""

from __future__ import annotations

import heapq
import os
import re
import struct
import sys
import time
import zlib

import yaml

# the MCAP magic and the optional chunk codecs are the writer's: one definition for both directions
from .mcapwriter import MAGIC, McapWriter, lz4frame, zstandard

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
INFINITE_NS = 2**63 - 1
SEPARATOR = '=' * 80

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F


class BagError(Exception):
    """A bag problem a user can act on: the message names the file (and offset where it applies)."""

    def __init__(self, message: str, path: str | None = None, offset: int | None = None):
        self.path, self.offset, self.reason = path, offset, message
        where = ''
        if path is not None:
            where = f'{path}'
            if offset is not None:
                where += f' at byte offset {offset}'
            where += ': '
        super().__init__(where + message)


# ------------------------------------------------------------------------------------------------
# Message definitions (schema text)

_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
PRIMITIVE_TYPES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
                             'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> ('sensor_msgs', 'msg', 'JointState')."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*', p) for p in parts):
        raise BagError(f'message type name {type_name!r} is not of the form pkg/msg/Type')
    return parts[0], parts[1], parts[2]


def share_dirs() -> list[str]:
    """Directories that hold <pkg>/msg/*.msg: every ament prefix, then this interpreter's prefix."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    out = []
    for p in prefixes:
        d = os.path.join(p, 'share')
        if d not in out and os.path.isdir(d):
            out.append(d)
    return out


class MsgDefinitions:
    """Finds .msg files and builds the full concatenated ``ros2msg`` definition, as rosbag2 does."""

    def __init__(self, search_dirs: list[str] | None = None):
        self.search_dirs = list(search_dirs) if search_dirs is not None else share_dirs()
        self._texts: dict[str, str] = {}
        self._full: dict[str, str] = {}

    def text(self, type_name: str) -> str:
        pkg, kind, name = split_type_name(type_name)
        key = f'{pkg}/{kind}/{name}'
        if key not in self._texts:
            for d in self.search_dirs:
                path = os.path.join(d, pkg, kind, name + '.msg')
                if os.path.isfile(path):
                    with open(path, encoding='utf-8') as fh:
                        self._texts[key] = fh.read()
                    break
            else:
                raise BagError(f'no .msg definition of {key} under {", ".join(self.search_dirs) or "(nothing)"}')
        return self._texts[key]

    @staticmethod
    def dependencies(text: str, package: str) -> list[str]:
        deps = set()
        for m in _FIELD_TYPE.finditer(text):
            t = m.group(1)
            if t in PRIMITIVE_TYPES:
                continue
            deps.add(t if '/' in t else f'{package}/{t}')
        return sorted(deps)

    def full_text(self, type_name: str) -> str:
        if type_name in self._full:
            return self._full[type_name]
        seen: set[str] = set()

        def append(name: str, depth: int) -> str:
            if depth <= 0:
                raise BagError(f'message definition of {type_name} nests too deeply')
            text = self.text(name)
            out = text
            for dep in self.dependencies(text, split_type_name(name)[0]):
                if dep not in seen:
                    seen.add(dep)
                    out += '\n' + SEPARATOR + '\n' + f'MSG: {dep}\n' + append(dep, depth - 1)
            return out

        self._full[type_name] = full = append(type_name, 50)
        return full


# ------------------------------------------------------------------------------------------------
# QoS profiles (rosbag2 metadata version 9)

def _duration(ns: int) -> dict:
    ns = INFINITE_NS if ns is None or ns >= INFINITE_NS or ns < 0 else int(ns)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def duration_ns(d: dict) -> int:
    return int(d.get('sec', 0)) * 1_000_000_000 + int(d.get('nsec', 0))


def qos_profile(history='keep_last', depth=10, reliability='reliable', durability='volatile', deadline_ns=None,
                lifespan_ns=None, liveliness='automatic', liveliness_lease_duration_ns=None,
                avoid_ros_namespace_conventions=False) -> dict:
    """A QoS profile dict in rosbag2 v9 layout; durations in ns, None = infinite."""
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability, 'durability': durability,
        'deadline': _duration(deadline_ns), 'lifespan': _duration(lifespan_ns), 'liveliness': liveliness,
        'liveliness_lease_duration': _duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_to_yaml(profiles: list[dict]) -> str:
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False) if profiles else ''


def qos_from_yaml(text) -> list[dict]:
    if not text:
        return []
    data = yaml.safe_load(text) if isinstance(text, str) else text
    if data is None:
        return []
    if not isinstance(data, list) or not all(isinstance(p, dict) for p in data):
        raise BagError(f'offered_qos_profiles is not a list of QoS profiles: {text!r:.200}')
    return data


def adapt_request_to_offers(offers: list[dict], depth: int) -> dict:
    """Subscription QoS as ``ros2 topic echo`` / rosbag2 choose it: best effort, volatile, unless
    every publisher offers reliable (then reliable) / transient local (then transient local)."""
    reliable = bool(offers) and all(o.get('reliability') == 'reliable' for o in offers)
    latched = bool(offers) and all(o.get('durability') == 'transient_local' for o in offers)
    return qos_profile(depth=depth, reliability='reliable' if reliable else 'best_effort',
                       durability='transient_local' if latched else 'volatile')


def adapt_offer_to_recorded(offers: list[dict], depth: int) -> dict:
    """Publisher QoS for replay from the recorded offers (as rosbag2's player): reliable and/or
    transient local only when every recorded publisher offered it; default reliable when unknown."""
    if not offers:
        return qos_profile(depth=depth)
    reliable = all(o.get('reliability') == 'reliable' for o in offers)
    latched = all(o.get('durability') == 'transient_local' for o in offers)
    depths = [int(o.get('depth') or 0) for o in offers]
    return qos_profile(depth=max([depth] + depths), reliability='reliable' if reliable else 'best_effort',
                       durability='transient_local' if latched else 'volatile')


# ------------------------------------------------------------------------------------------------
# metadata.yaml

def _ts(ns):
    return {'nanoseconds_since_epoch': int(ns)}


def _dur(ns):
    return {'nanoseconds': int(ns)}


def bag_metadata(files: list[dict], topics: list[dict], custom_data: dict | None = None) -> dict:
    """files: {path, start, end, count}; topics: {name, type, qos (list of dicts), type_hash, count}."""
    counted = [f for f in files if f['count']]
    start = min((f['start'] for f in counted), default=0)
    end = max((f['end'] for f in counted), default=0)
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': _dur(end - start if counted else 0),
        'starting_time': _ts(start),
        'message_count': sum(f['count'] for f in files),
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': t['name'], 'type': t['type'], 'serialization_format': MESSAGE_ENCODING,
                'offered_qos_profiles': list(t.get('qos') or []), 'type_description_hash': t.get('type_hash', ''),
            },
            'message_count': int(t.get('count', 0)),
        } for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': [{'path': f['path'], 'starting_time': _ts(f['start'] if f['count'] else 0),
                   'duration': _dur(f['end'] - f['start'] if f['count'] else 0), 'message_count': f['count']}
                  for f in files],
        'custom_data': dict(custom_data or {}),
        'ros_distro': ROS_DISTRO,
    }}


def dump_yaml(data) -> str:
    dumper = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
    return yaml.dump(data, Dumper=dumper, sort_keys=False, default_flow_style=False, allow_unicode=True)


def write_metadata(bag_dir: str, meta: dict):
    """Replace metadata.yaml atomically (temporary file in the bag, fsync, rename); never a partial file."""
    tmp = os.path.join(bag_dir, f'.{METADATA_FILE}.tmp')
    try:
        with open(tmp, 'w', encoding='utf-8') as fh:
            fh.write(dump_yaml(meta))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, os.path.join(bag_dir, METADATA_FILE))
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


MAX_METADATA_BYTES = 1 << 20         # a metadata.yaml larger than this is refused (bounded time and memory)
MAX_OFFSET_LOOKUP_BYTES = 256 << 10  # error offsets in metadata.yaml are looked up only in files up to this size
MIN_METADATA_VERSION = 1


def _yaml_offset(text: str, keys: tuple) -> int | None:
    """Byte offset in ``text`` of the YAML node at ``keys`` (mapping keys / list indexes), if found."""
    if len(text) > MAX_OFFSET_LOOKUP_BYTES:        # a second parse of a big file: not worth its time
        return None
    try:
        loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
        node = yaml.compose(text, Loader=loader)
        for k in keys:
            if isinstance(node, yaml.MappingNode):
                node = next(v for kn, v in node.value if kn.value == k)
            elif isinstance(node, yaml.SequenceNode):
                node = node.value[k]
            else:
                return None
        return len(text[:node.start_mark.index].encode('utf-8', 'surrogatepass'))
    except Exception:  # noqa: BLE001 - the offset is a courtesy; the error is raised anyway
        return None


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def safe_member(bag_dir: str, rel, path: str | None = None) -> str:
    """The path of a file the metadata lists, refused unless it stays inside the bag directory."""
    where = path or os.path.join(bag_dir, METADATA_FILE)
    if not isinstance(rel, str) or not rel or '\0' in rel:
        raise BagError(f'relative_file_paths entry {rel!r:.100} is not a file name', path=where)
    if os.path.isabs(rel) or '..' in rel.replace('\\', '/').split('/'):
        raise BagError(f'relative_file_paths entry {rel!r:.200} leaves the bag directory (absolute or ..); '
                       'refused', path=where)
    full = os.path.join(bag_dir, rel)
    root = os.path.realpath(bag_dir)
    if os.path.commonpath([root, os.path.realpath(full)]) != root:
        raise BagError(f'relative_file_paths entry {rel!r:.200} resolves outside the bag directory '
                       '(a symbolic link?); refused', path=where)
    return full


def validate_metadata(info, text: str = '', path: str | None = None, bag_dir: str | None = None) -> dict:
    """Check the fields the tools use: types, version, counts >= 0, times, file paths inside the bag.

    Raises BagError naming the file, the field and (when it can be found) its byte offset.
    """
    def fail(keys, why):
        field = '.'.join(str(k) for k in keys)
        raise BagError(f'{field}: {why}', path=path,
                       offset=_yaml_offset(text, ('rosbag2_bagfile_information',) + tuple(keys)) if text else None)

    def count(v, keys):
        if not _is_int(v):
            fail(keys, f'{v!r:.60} is not an integer')
        if v < 0:
            fail(keys, f'{v} is negative')
        return v

    def ns(d, key, keys):
        if not isinstance(d, dict) or not _is_int(d.get(key)):
            fail(keys, f'must be a mapping with an integer {key!r}')
        if not 0 <= d[key] < 2 ** 64:
            fail(keys + (key,), f'{d[key]} is out of range (0 .. 2^64-1)')

    if not isinstance(info, dict):
        fail((), 'not a mapping')
    version = info.get('version')
    if not _is_int(version):
        fail(('version',), f'{version!r:.60} is not an integer')
    if not MIN_METADATA_VERSION <= version <= METADATA_VERSION:
        fail(('version',), f'{version} is not supported (this reader knows {MIN_METADATA_VERSION}..'
                           f'{METADATA_VERSION})')
    if info.get('storage_identifier') != 'mcap':
        fail(('storage_identifier',), f'storage {info.get("storage_identifier")!r:.60} is not supported, only mcap')
    count(info.get('message_count'), ('message_count',))
    if 'starting_time' in info:
        ns(info['starting_time'], 'nanoseconds_since_epoch', ('starting_time',))
    if 'duration' in info:
        ns(info['duration'], 'nanoseconds', ('duration',))
    rels = info.get('relative_file_paths')
    if not isinstance(rels, list):
        fail(('relative_file_paths',), 'not a list')
    if len(set(map(str, rels))) != len(rels):
        fail(('relative_file_paths',), 'lists a file twice')
    for i, rel in enumerate(rels):
        if bag_dir is not None:
            try:
                safe_member(bag_dir, rel, path)
            except BagError as e:
                fail(('relative_file_paths', i), e.reason)
    topics = info.get('topics_with_message_count')
    if not isinstance(topics, list):
        fail(('topics_with_message_count',), 'not a list')
    for i, t in enumerate(topics):
        keys = ('topics_with_message_count', i)
        if not isinstance(t, dict) or not isinstance(t.get('topic_metadata'), dict):
            fail(keys, 'must be a mapping with topic_metadata')
        m = t['topic_metadata']
        for k in ('name', 'type'):
            if not isinstance(m.get(k), str):
                fail(keys + ('topic_metadata', k), f'{m.get(k)!r:.60} is not a string')
        m.setdefault('serialization_format', MESSAGE_ENCODING)
        count(t.get('message_count'), keys + ('message_count',))
    files = info.get('files', [])
    if not isinstance(files, list):
        fail(('files',), 'not a list')
    for i, f in enumerate(files):
        if not isinstance(f, dict):
            fail(('files', i), 'not a mapping')
        if 'message_count' in f:
            count(f['message_count'], ('files', i, 'message_count'))
        if 'duration' in f:
            ns(f['duration'], 'nanoseconds', ('files', i, 'duration'))
        if 'starting_time' in f:
            ns(f['starting_time'], 'nanoseconds_since_epoch', ('files', i, 'starting_time'))
    return info


def read_metadata(bag_dir: str) -> dict:
    """metadata.yaml of ``bag_dir``, validated (:func:`validate_metadata`); BagError otherwise.

    Larger than MAX_METADATA_BYTES (1 MiB), not UTF-8, not YAML or not a rosbag2 layout: one
    BagError naming the file (and the byte offset where one applies).
    """
    path = os.path.join(bag_dir, METADATA_FILE)
    if not os.path.isdir(bag_dir):
        raise BagError('no such bag directory', path=bag_dir)
    if not os.path.isfile(path):
        raise BagError(f'{METADATA_FILE} is missing (run: kamanbare-bag reindex {bag_dir})', path=bag_dir)
    try:
        with open(path, 'rb') as fh:
            raw = fh.read(MAX_METADATA_BYTES + 1)
    except OSError as e:
        raise BagError(f'cannot read: {e.strerror}', path=path) from None
    if len(raw) > MAX_METADATA_BYTES:
        raise BagError(f'larger than {MAX_METADATA_BYTES} bytes (the limit for a metadata file); refused',
                       path=path, offset=MAX_METADATA_BYTES)
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as e:
        raise BagError(f'not UTF-8 text ({e.reason})', path=path, offset=e.start) from None
    try:
        data = yaml.load(text, Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
    except yaml.YAMLError as e:
        mark = getattr(e, 'problem_mark', None)
        offset = len(text[:mark.index].encode('utf-8', 'surrogatepass')) if mark is not None else None
        why = ' '.join(str(getattr(e, 'problem', None) or e).split())
        raise BagError(f'not valid YAML: {why:.200}', path=path, offset=offset) from None
    except (RecursionError, MemoryError, ValueError, TypeError, OverflowError) as e:
        raise BagError(f'not a usable YAML document ({type(e).__name__})', path=path) from None
    if not isinstance(data, dict) or not isinstance(data.get('rosbag2_bagfile_information'), dict):
        raise BagError('not a rosbag2 metadata file (no rosbag2_bagfile_information mapping)', path=path, offset=0)
    return validate_metadata(data['rosbag2_bagfile_information'], text, path, bag_dir)


# ------------------------------------------------------------------------------------------------
# Writer

class BagWriter:
    """Writes a rosbag2 bag directory. ``flush()`` makes everything written so far readable after a
    crash (up to that point); ``close()`` writes summaries and metadata.yaml."""

    def __init__(self, bag_dir: str, compression: str = 'none', chunk_size: int = 1 << 20,
                 max_bag_size: int = 0, max_bag_duration_ns: int = 0, custom_data: dict | None = None,
                 append: bool = False, log=None):
        """``append``: an existing bag directory is continued in a new file (a recorder restarted
        after a crash): its files are first reindexed (a file cut off by the crash keeps every message
        up to its last flushed chunk) and stay part of the bag; messages between that flush and the
        restart are the gap."""
        if compression not in ('none', 'zstd', 'lz4'):
            raise BagError(f'unknown chunk compression {compression!r} (none, zstd, lz4)')
        if compression == 'lz4' and lz4frame is None:
            raise BagError('lz4 compression needs the lz4 package; use zstd')
        self._prior_files: list[dict] = []
        self._prior_topics: dict[str, dict] = {}
        if os.path.exists(bag_dir):
            if not append:
                raise BagError('output directory already exists', path=bag_dir)
            if mcap_files(bag_dir):
                self._load_prior(reindex(bag_dir, log=log or (lambda m: None)))
        else:
            os.makedirs(bag_dir)
        self.dir = bag_dir
        self.name = os.path.basename(os.path.normpath(bag_dir))
        self.compression = '' if compression == 'none' else compression
        self.chunk_size = chunk_size
        self.max_bag_size = max_bag_size
        self.max_bag_duration_ns = max_bag_duration_ns
        self._check_split = bool(max_bag_size or max_bag_duration_ns)
        self.custom_data = custom_data
        self.topics: list[dict] = []
        self._counts: list[int] = []          # messages per topic
        self._cids: list[int] = []            # topic -> channel id in the current file (0: not yet)
        self.files: list[dict] = []
        self._writer: McapWriter | None = None
        self._stream = None
        self._schemas: dict[str, int] = {}    # type -> schema id in the current file
        self.closed = False
        self.failed: BagError | None = None   # set when a write failed (disk full): the writer has stopped
        self._good_pos = 0                    # bytes of the current file known to be with the OS
        self._open_file()
        self._flushed_meta = self.metadata()
        self._good_history[0] = (self._good_pos, self._good_crc, self._flushed_meta)
        write_metadata(self.dir, self._flushed_meta)

    def _load_prior(self, meta: dict):
        info = meta['rosbag2_bagfile_information']
        for f in info['files']:
            start = int((f.get('starting_time') or {}).get('nanoseconds_since_epoch', 0))
            dur = int((f.get('duration') or {}).get('nanoseconds', 0))
            self._prior_files.append({'path': f['path'], 'start': start, 'end': start + dur,
                                      'count': int(f.get('message_count', 0))})
        for t in info['topics_with_message_count']:
            tm = t['topic_metadata']
            self._prior_topics[tm['name']] = {'name': tm['name'], 'type': tm['type'],
                                              'qos': list(tm.get('offered_qos_profiles') or []),
                                              'type_hash': tm.get('type_description_hash', ''),
                                              'count': int(t.get('message_count', 0))}

    # -- files
    def _open_file(self):
        n = len(self._prior_files) + len(self.files)
        while os.path.exists(os.path.join(self.dir, f'{self.name}_{n}.mcap')):
            n += 1                              # a file on disk the metadata did not list: never overwritten
        path = f'{self.name}_{n}.mcap'
        self._stream = open(os.path.join(self.dir, path), 'wb', buffering=1 << 20)
        self._writer = McapWriter(self._stream, chunk_size=self.chunk_size, compression=self.compression)
        self._writer.start(profile=PROFILE, library='kamanbare-bag 0.1')
        self._stream.flush()
        self._good_pos, self._good_crc = self._writer.pos, self._writer.data_crc
        # the last flushed positions of this file (newest last): a failed write cuts back to the newest one
        # that leaves room for the closing records
        self._good_history = [(self._good_pos, self._good_crc, getattr(self, '_flushed_meta', None))]
        self._cids = [0] * len(self.topics)
        self._schemas.clear()
        self.files.append({'path': path, 'start': 0, 'end': 0, 'count': 0})
        self._f_start = self._f_end = 0
        self._f_count = 0

    def _sync(self):
        f = self.files[-1]
        f['start'], f['end'], f['count'] = self._f_start, self._f_end, self._f_count
        for t, n in zip(self.topics, self._counts):
            t['count'] = n

    def _close_file(self):
        w = self._writer
        w.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(self.metadata())})
        w.finish()
        self._stream.close()
        self._writer = self._stream = None

    def split(self):
        try:
            self._close_file()
            self._open_file()
            write_metadata(self.dir, self.metadata())
        except OSError as e:
            self._fail(e)

    def _fail(self, e: OSError):
        """A write failed (disk full, file size limit...): keep what was flushed readable, then stop.

        The current file is cut back to the end of its last flushed chunk and closed with a Data End
        record and a footer without summary (a valid MCAP file, a few dozen bytes, fitting in the space
        the cut freed; when the limit falls right after that flush and they do not fit, to the flush
        before it, and so on); metadata.yaml is rewritten for what was flushed when that is possible (else
        the previous one, written at the last flush, stays). Raises BagError naming the file.
        """
        path = self.current_file if self.files else self.dir
        good = self._good_pos
        kept = self._flushed_meta['rosbag2_bagfile_information']['message_count'] \
            if getattr(self, '_flushed_meta', None) else 0
        closed_ok = False
        stream, self._stream, self._writer = self._stream, None, None
        if stream is not None:
            try:
                stream.raw.close()             # drop the unwritten buffer: it must not land after the footer
            except (OSError, ValueError):
                pass
            try:
                stream.close()
            except (OSError, ValueError):
                pass
            # newest flush first; where the closing records do not fit (the limit is right after a flush),
            # cut back to the flush before, and so on
            history = list(getattr(self, '_good_history', [(good, self._good_crc, None)]))
            try:
                fd = os.open(path, os.O_WRONLY)
                try:
                    for pos, crc, meta in reversed(history):
                        if pos < len(MAGIC):
                            break
                        tail = (bytes([OP_DATA_END]) + _U64.pack(4) + _U32.pack(crc) + bytes([OP_FOOTER]) +
                                _U64.pack(20) + _U64.pack(0) + _U64.pack(0) + _U32.pack(0) + MAGIC)
                        try:
                            os.ftruncate(fd, pos)
                            # a write that reaches the limit is cut short without an error: check its length
                            if os.pwrite(fd, tail, pos) != len(tail):
                                continue
                        except OSError:
                            continue
                        good, closed_ok = pos, True
                        if meta is not None and meta is not getattr(self, '_flushed_meta', None):
                            self._flushed_meta = meta
                            kept = meta['rosbag2_bagfile_information']['message_count']
                        break
                    try:
                        os.fsync(fd)
                    except OSError:
                        pass
                finally:
                    os.close(fd)
            except OSError:
                pass
        meta_ok = True
        if getattr(self, '_flushed_meta', None):
            try:
                write_metadata(self.dir, self._flushed_meta)
            except OSError:
                meta_ok = False
        self.closed = True
        self._kept = kept if closed_ok else None
        state = (f'kept the {kept} messages flushed before (file closed at byte {good}, readable)' if closed_ok
                 else f'kept the bytes 0..{good} (run: kamanbare-bag reindex {self.dir} when there is space)')
        if not meta_ok:
            state += f'; {METADATA_FILE} is that of the last flush'
        self.failed = BagError(f'cannot write: {e.strerror or e}; recording stopped, {state}', path=path)
        raise self.failed

    @property
    def current_file(self) -> str:
        return os.path.join(self.dir, self.files[-1]['path'])

    # -- topics and messages
    def add_topic(self, name: str, type_name: str, schema_text: str | None, qos: list[dict],
                  type_hash: str = '') -> int:
        """Registers a topic; returns the id to pass to ``write``. ``schema_text`` None = unknown."""
        self.topics.append({'name': name, 'type': type_name, 'schema': schema_text, 'qos': list(qos),
                            'type_hash': type_hash or '', 'count': 0})
        self._counts.append(0)
        self._cids.append(0)
        return len(self.topics) - 1

    def _register(self, tid: int) -> int:
        t = self.topics[tid]
        sid = self._schemas.get(t['type'])
        if sid is None:
            if t['schema'] is None:
                sid = self._writer.register_schema(t['type'], '', b'')
            else:
                sid = self._writer.register_schema(t['type'], SCHEMA_ENCODING, t['schema'].encode())
            self._schemas[t['type']] = sid
        meta = {'offered_qos_profiles': qos_to_yaml(t['qos']), 'topic_type_hash': t['type_hash']}
        cid = self._cids[tid] = self._writer.register_channel(t['name'], MESSAGE_ENCODING, sid, meta)
        return cid

    def write(self, tid: int, data: bytes, log_time: int, publish_time: int | None = None):
        if self.closed:
            raise self.failed or BagError('the bag writer is closed', path=self.dir)
        try:
            self._write(tid, data, log_time, publish_time)
        except OSError as e:
            self._fail(e)

    def _write(self, tid: int, data: bytes, log_time: int, publish_time: int | None):
        if self._check_split and self._f_count and (
                (self.max_bag_size and self._writer.pos + self._writer.pending_bytes >= self.max_bag_size) or
                (self.max_bag_duration_ns and log_time - self._f_start >= self.max_bag_duration_ns)):
            self.split()
        cid = self._cids[tid] or self._register(tid)
        self._writer.add_message(cid, log_time, data, log_time if publish_time is None else publish_time)
        if self._f_count:
            if log_time < self._f_start:
                self._f_start = log_time
            elif log_time > self._f_end:
                self._f_end = log_time
        else:
            self._f_start = self._f_end = log_time
        self._f_count += 1
        self._counts[tid] += 1

    def flush(self, metadata: bool = True):
        """Close the open chunk and hand everything to the OS: a kill -9 keeps it."""
        if self._writer is None:
            return
        try:
            self._writer.flush_chunk()
            self._stream.flush()
            self._good_pos, self._good_crc = self._writer.pos, self._writer.data_crc
            meta = self.metadata()
            self._flushed_meta = meta
            self._good_history = (self._good_history + [(self._good_pos, self._good_crc, meta)])[-16:]
            if metadata:
                write_metadata(self.dir, meta)
        except OSError as e:
            self._fail(e)

    def metadata(self) -> dict:
        self._sync()
        if not self._prior_files:
            return bag_metadata(self.files, self.topics, self.custom_data)
        topics = {name: dict(t) for name, t in self._prior_topics.items()}
        for t in self.topics:
            if t['name'] in topics:
                topics[t['name']]['count'] += t['count']
            else:
                topics[t['name']] = dict(t)
        return bag_metadata(self._prior_files + self.files, list(topics.values()), self.custom_data)

    @property
    def message_count(self) -> int:
        """Messages in the bag (after a write error: those kept, when known)."""
        if self.failed is not None and getattr(self, '_kept', None) is not None:
            return self._kept
        return sum(self._counts) + sum(f['count'] for f in self._prior_files)

    def close(self):
        if self.closed:
            return
        try:
            self._close_file()
        except OSError as e:
            self._fail(e)
        self.closed = True
        try:
            write_metadata(self.dir, self.metadata())
        except OSError as e:
            raise BagError(f'cannot write {METADATA_FILE}: {e.strerror or e} (the .mcap files are complete; '
                           f'run: kamanbare-bag reindex {self.dir})', path=self.dir) from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ------------------------------------------------------------------------------------------------
# Reader: our own strict MCAP record scanner (offsets in every error)

_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_MSG_HEAD = struct.Struct('<HIQQ')
_CHUNK_HEAD = struct.Struct('<QQQI')


class _Cursor:
    __slots__ = ('buf', 'pos', 'end')

    def __init__(self, buf, pos=0, end=None):
        self.buf, self.pos, self.end = buf, pos, len(buf) if end is None else end

    def need(self, n):
        if self.pos + n > self.end:
            raise ValueError('record content ends early')

    def u16(self):
        self.need(2)
        v = _U16.unpack_from(self.buf, self.pos)[0]
        self.pos += 2
        return v

    def u32(self):
        self.need(4)
        v = _U32.unpack_from(self.buf, self.pos)[0]
        self.pos += 4
        return v

    def u64(self):
        self.need(8)
        v = _U64.unpack_from(self.buf, self.pos)[0]
        self.pos += 8
        return v

    def bytes(self, n):
        self.need(n)
        v = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return v

    def string(self):
        return self.bytes(self.u32()).decode('utf-8')

    def strmap(self):
        n = self.u32()
        stop = self.pos + n
        if stop > self.end:
            raise ValueError('map ends after the record')
        out = {}
        while self.pos < stop:
            k = self.string()
            out[k] = self.string()
        return out


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        if zstandard is None:
            raise ValueError('zstd chunk but the zstandard package is missing')
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        if lz4frame is None:
            raise ValueError('lz4 chunk but the lz4 package is missing')
        return lz4frame.decompress(data)
    raise ValueError(f'unknown chunk compression {compression!r}')


class FileScan:
    """Result of scanning one MCAP file."""

    def __init__(self, path):
        self.path = path
        self.profile = None
        self.schemas: dict[int, tuple[str, str, bytes]] = {}   # id -> (name, encoding, data)
        self.channels: dict[int, dict] = {}                     # id -> {topic, encoding, schema_id, metadata}
        self.chunks: list[tuple[int, int, int, int]] = []       # (start_time, end_time, offset, length)
        self.loose: list[tuple[int, int]] = []                  # messages outside chunks: (log_time, offset)
        self.metadata: dict[str, dict] = {}
        self.count = 0
        self.topic_counts: dict[int, int] = {}
        self.start = self.end = 0
        self.complete = False          # footer + closing magic present
        self.good_until = 0            # byte offset after the last fully valid record of the data section
        self.compression = ''
        self.error: BagError | None = None


def _parse_records(fs: FileScan, buf, pos: int, end: int, base: int, in_chunk: bool, on_message):
    """Parse records of buf[pos:end]; base = file offset of buf[0] (for messages)."""
    while pos < end:
        if end - pos < 9:
            raise _Trunc(pos, 'record header cut off')
        op = buf[pos]
        length = _U64.unpack_from(buf, pos + 1)[0]
        start = pos + 9
        stop = start + length
        if stop > end:
            raise _Trunc(pos, f'record (opcode 0x{op:02x}, {length} bytes) cut off')
        c = _Cursor(buf, start, stop)
        try:
            if op == OP_MESSAGE:
                if length < _MSG_HEAD.size:
                    raise ValueError('message record too short')
                cid, _seq, log_time, pub_time = _MSG_HEAD.unpack_from(buf, start)
                if cid not in fs.channels:
                    raise ValueError(f'message on unknown channel id {cid}')
                if on_message is not None:
                    on_message(log_time, pub_time, cid, bytes(buf[start + _MSG_HEAD.size:stop]))
                else:
                    if fs.count == 0 or log_time < fs.start:
                        fs.start = log_time
                    if log_time > fs.end:
                        fs.end = log_time
                    fs.count += 1
                    fs.topic_counts[cid] = fs.topic_counts.get(cid, 0) + 1
                    if not in_chunk:
                        fs.loose.append((log_time, base + pos))
            elif op == OP_SCHEMA:
                sid = c.u16()
                name = c.string()
                enc = c.string()
                data = c.bytes(c.u32())
                fs.schemas[sid] = (name, enc, data)
            elif op == OP_CHANNEL:
                cid = c.u16()
                sid = c.u16()
                topic = c.string()
                enc = c.string()
                meta = c.strmap()
                if sid != 0 and sid not in fs.schemas:
                    raise ValueError(f'channel {topic!r} refers to unknown schema id {sid}')
                fs.channels[cid] = {'topic': topic, 'encoding': enc, 'schema_id': sid, 'metadata': meta}
            elif op == OP_CHUNK and not in_chunk:
                t0, t1, usize, ucrc = _CHUNK_HEAD.unpack_from(buf, start) if length >= 28 else (0, 0, 0, 0)
                if usize > MAX_CHUNK_BYTES:
                    raise ValueError(f'chunk of {usize} uncompressed bytes (more than {MAX_CHUNK_BYTES}: implausible)')
                c.pos = start + 28
                comp = c.string()
                n = c.u64()
                data = c.bytes(n)
                try:
                    raw = _decompress(comp, data, usize)
                except Exception as e:
                    raise ValueError(f'chunk does not decompress ({comp}): {e}') from None
                if len(raw) != usize:
                    raise ValueError(f'chunk decompresses to {len(raw)} bytes, header says {usize}')
                if ucrc and zlib.crc32(raw) != ucrc:
                    raise ValueError('chunk CRC mismatch (corrupt data)')
                fs.compression = comp
                if on_message is None:
                    n0 = fs.count
                    try:
                        _parse_records(fs, raw, 0, len(raw), None, True, None)
                    except _Trunc as t:
                        raise ValueError(f'inside chunk: {t.why} at chunk byte {t.pos}') from None
                    if fs.count > n0:
                        fs.chunks.append((t0, t1, base + pos, stop - pos))
                else:
                    _parse_records(fs, raw, 0, len(raw), None, True, on_message)
            elif op == OP_METADATA:
                name = c.string()
                fs.metadata[name] = c.strmap()
            elif op == OP_HEADER:
                fs.profile = c.string()
            elif op in (OP_FOOTER, OP_DATA_END) and not in_chunk:
                return pos, op
            # other records (indexes, attachments, statistics) are not needed to read messages
        except _Trunc:
            raise
        except (ValueError, UnicodeDecodeError, struct.error) as e:
            raise _Corrupt(pos, f'bad record (opcode 0x{op:02x}): {e}') from None
        pos = stop
        if not in_chunk:
            fs.good_until = base + pos
    return pos, None


class _Trunc(Exception):
    def __init__(self, pos, why):
        self.pos, self.why = pos, why


class _Corrupt(Exception):
    def __init__(self, pos, why):
        self.pos, self.why = pos, why


MAX_CHUNK_BYTES = 1 << 30         # an uncompressed chunk larger than this is refused (bounded memory)
FOOTER_SIZE = 9 + 20              # opcode, length, summary_start, summary_offset_start, summary_crc


def _check_tail(buf, pos: int, op: int):
    """The end of a complete file: Data End (its CRC when set), the summary section's records, the
    Footer (its length, its offsets within the file, the summary CRC when set), the closing magic."""
    n = len(buf)
    fpos = n - len(MAGIC) - FOOTER_SIZE
    if op == OP_DATA_END:
        length = _U64.unpack_from(buf, pos + 1)[0]
        if length < 4:
            raise _Corrupt(pos, f'data end record of {length} bytes (at least 4)')
        data_crc = _U32.unpack_from(buf, pos + 9)[0]
        if data_crc and zlib.crc32(memoryview(buf)[:pos]) != data_crc:
            raise _Corrupt(pos, 'data section CRC mismatch (corrupt data)')
        section = pos + 9 + length
    else:
        section = pos
    if fpos < section or buf[fpos] != OP_FOOTER:
        raise _Corrupt(min(max(section, 0), n), 'no footer record just before the closing magic')
    flen = _U64.unpack_from(buf, fpos + 1)[0]
    if flen != 20:
        raise _Corrupt(fpos, f'footer record length {flen} (must be 20)')
    summary_start, summary_offset_start, summary_crc = struct.unpack_from('<QQI', buf, fpos + 9)
    if summary_start == 0:
        if summary_offset_start != 0:
            raise _Corrupt(fpos, f'footer: summary offset start {summary_offset_start} without a summary section')
        return
    if not section <= summary_start <= fpos:
        raise _Corrupt(fpos, f'footer: summary start {summary_start} is outside the summary section '
                             f'({section}..{fpos})')
    if summary_offset_start and not summary_start <= summary_offset_start <= fpos:
        raise _Corrupt(fpos, f'footer: summary offset start {summary_offset_start} is outside the summary '
                             f'section ({summary_start}..{fpos})')
    if summary_crc and zlib.crc32(memoryview(buf)[summary_start:fpos + 9 + 16]) != summary_crc:
        raise _Corrupt(fpos, 'summary CRC mismatch (corrupt summary or footer)')
    p = summary_start
    while p < fpos:                                   # every summary record fits in the section
        if fpos - p < 9:
            raise _Corrupt(p, 'summary record header cut off')
        rop, rlen = buf[p], _U64.unpack_from(buf, p + 1)[0]
        if rlen > fpos - p - 9:
            raise _Corrupt(p, f'summary record (opcode 0x{rop:02x}, {rlen} bytes) runs past the footer')
        if rop == OP_SUMMARY_OFFSET and rlen >= 17:
            gstart, glen = _U64.unpack_from(buf, p + 10)[0], _U64.unpack_from(buf, p + 18)[0]
            if not summary_start <= gstart <= fpos or glen > fpos - gstart:
                raise _Corrupt(p, f'summary offset record points at {gstart}+{glen}, outside the summary section')
        p += 9 + rlen
    if p != fpos:
        raise _Corrupt(fpos, 'summary section does not end at the footer')


def scan_mcap(path: str, strict: bool = True) -> FileScan:
    """Read every record of the data section of an MCAP file, check chunk CRCs and structure.

    strict: raise BagError at the first problem (naming path and offset). Otherwise return what was
    valid, with ``error`` set and ``good_until`` = the offset up to which the file is usable."""
    fs = FileScan(path)
    try:
        with open(path, 'rb') as fh:
            buf = fh.read()
    except OSError as e:
        raise BagError(f'cannot read: {e.strerror}', path=path) from None
    try:
        if len(buf) < len(MAGIC) or buf[:8] != MAGIC:
            raise _Corrupt(0, 'not an MCAP file (bad magic)')
        if len(buf) < 17 or buf[8] != OP_HEADER:
            raise _Trunc(8, 'header record missing')
        fs.good_until = 8
        pos, op = _parse_records(fs, buf, 8, len(buf), 0, False, None)
        if fs.profile is None:
            raise _Corrupt(8, 'no header record')
        if op is None:
            raise _Trunc(len(buf), 'file ends without a footer (recording was interrupted)')
        if buf[-8:] != MAGIC:
            raise _Trunc(len(buf), 'file ends without the closing magic')
        _check_tail(buf, pos, op)
        fs.complete = True
    except _Trunc as t:
        if len(buf) > 16 and buf[-8:] == MAGIC and t.pos < len(buf):  # complete file, bad record inside
            fs.error = BagError(f'corrupt: {t.why}', path, t.pos)
        else:
            fs.error = BagError(f'truncated: {t.why}; run: kamanbare-bag reindex '
                                f'{os.path.dirname(path) or "."}', path, t.pos)
    except _Corrupt as c:
        fs.error = BagError(f'corrupt: {c.why}', path, c.pos)
    if fs.error is not None and strict:
        raise fs.error
    return fs


def _iter_file_messages(fs: FileScan, start_ns: int | None, channels: set | None):
    """Messages of one scanned file in log-time order: (log_time, publish_time, channel_id, data)."""
    with open(fs.path, 'rb') as fh:
        buf = fh.read()
    # Chunks (and loose messages) in order of (start time, file offset); a message's sort key is
    # (log time, offset of its chunk, position in the chunk), so equal times keep file order. A
    # message is released once it sorts before the next unit's (start time, offset): nothing in a
    # unit not read yet can come before it.
    units = sorted([(t0, off, ln) for (t0, _t1, off, ln) in fs.chunks] + [(t, off, 0) for (t, off) in fs.loose])
    if start_ns is not None:
        ends = {off: t1 for (_t0, t1, off, _ln) in fs.chunks}
        units = [u for u in units if ends.get(u[1], u[0]) >= start_ns]
    heap: list = []
    seq = 0
    unit_off = 0

    def push(log_time, pub_time, cid, data):
        nonlocal seq
        if (channels is None or cid in channels) and (start_ns is None or log_time >= start_ns):
            heapq.heappush(heap, (log_time, unit_off, seq, pub_time, cid, data))
            seq += 1

    for i, (_t0, off, ln) in enumerate(units):
        unit_off = off
        if ln:
            _parse_records(fs, buf, off, off + ln, 0, False, push)
        else:  # one loose message record
            _parse_records(fs, buf, off, off + 9 + _U64.unpack_from(buf, off + 1)[0], 0, True, push)
        horizon = units[i + 1][:2] if i + 1 < len(units) else None
        while heap and (horizon is None or heap[0][:2] < horizon):
            log_time, _o, _s, pub_time, cid, data = heapq.heappop(heap)
            yield log_time, pub_time, cid, data


def mcap_files(bag_dir: str) -> list[str]:
    """The bag's .mcap files named <anything>_<N>.mcap, in N order."""
    if not os.path.isdir(bag_dir):
        raise BagError('no such bag directory', path=bag_dir)
    found = []
    for name in os.listdir(bag_dir):
        m = re.fullmatch(r'.*_(\d+)\.mcap', name)
        if m:
            safe_member(bag_dir, name, path=os.path.join(bag_dir, name))
            found.append((int(m.group(1)), name))
    return [os.path.join(bag_dir, n) for _, n in sorted(found)]


def flushed_counts(bag_dir: str) -> dict:
    """topic -> messages on disk in a bag being recorded (complete chunks of every file so far);
    {} while the bag directory or its first file does not exist yet. For watching a live recording."""
    counts: dict = {}
    try:
        files = mcap_files(bag_dir)
    except BagError:
        return counts
    for path in files:
        fs = scan_mcap(path, strict=False)
        for cid, n in fs.topic_counts.items():
            ch = fs.channels.get(cid)
            if ch is not None:
                counts[ch['topic']] = counts.get(ch['topic'], 0) + n
    return counts


class BagReader:
    """A validated bag directory. Construction scans every file (so no playback starts on a bag
    that would fail half way); ``messages()`` then streams them in log-time order."""

    def __init__(self, bag_dir: str, partial: bool = False):
        """``partial``: a file cut off by a crash (no footer) is read up to its last complete chunk
        instead of being an error (``self.partial`` lists such files with what was kept); a corrupt
        file is an error either way."""
        self.dir = bag_dir
        self.info = read_metadata(bag_dir)
        self.scans: list[FileScan] = []
        self.partial: list[str] = []
        for rel in self.info['relative_file_paths']:
            path = safe_member(bag_dir, rel)
            if not os.path.isfile(path):
                raise BagError('file listed in metadata.yaml is missing', path=path)
            fs = scan_mcap(path, strict=not partial)
            if fs.error is not None:
                if 'truncated' not in fs.error.reason:
                    raise fs.error
                self.partial.append(f'{path}: cut off at byte {fs.error.offset}, {fs.count} messages read')
            if fs.profile != PROFILE:
                raise BagError(f'MCAP profile is {fs.profile!r}, not {PROFILE!r}', path=path)
            self.scans.append(fs)
        # topics: name -> {type, qos, type_hash, files: {scan index: channel id}}
        self.topics: dict[str, dict] = {}
        for i, fs in enumerate(self.scans):
            for cid, ch in fs.channels.items():
                if ch['encoding'] != MESSAGE_ENCODING:
                    raise BagError(f'topic {ch["topic"]} has message encoding {ch["encoding"]!r}, not cdr',
                                   path=fs.path)
                schema = fs.schemas.get(ch['schema_id'])
                type_name = schema[0] if schema else ''
                t = self.topics.setdefault(ch['topic'], {
                    'name': ch['topic'], 'type': type_name, 'type_hash': ch['metadata'].get('topic_type_hash', ''),
                    'qos': qos_from_yaml(ch['metadata'].get('offered_qos_profiles', '')), 'channels': {},
                    'file': fs.path, 'count': 0})
                if t['type'] != type_name:
                    raise BagError(f'topic {ch["topic"]} changes type from {t["type"]} to {type_name}', path=fs.path)
                t['channels'][i] = cid
                t['count'] += fs.topic_counts.get(cid, 0)
        counted = [fs for fs in self.scans if fs.count]
        self.start = min((fs.start for fs in counted), default=0)
        self.end = max((fs.end for fs in counted), default=0)
        self.message_count = sum(fs.count for fs in self.scans)

    def messages(self, topics=None, start_ns: int | None = None):
        """Yields (topic, data, log_time, publish_time) in log-time order."""
        for fs in self.scans:
            names = {cid: ch['topic'] for cid, ch in fs.channels.items()}
            chans = None if topics is None else {cid for cid, n in names.items() if n in topics}
            if chans is not None and not chans:
                continue
            for log_time, pub_time, cid, data in _iter_file_messages(fs, start_ns, chans):
                yield names[cid], data, log_time, pub_time


# ------------------------------------------------------------------------------------------------
# reindex and info

def _rewrite(fs: FileScan, path: str, meta: dict):
    """Replace ``path`` by a complete MCAP file with the messages of a (truncated) scan, in order.

    Atomic: written to ``<file>.reindex.tmp`` in the same directory, fsynced, then renamed over the
    original; on any error the temporary file is removed and the original left as it was.
    """
    comp = fs.compression if fs.compression in ('', 'zstd') or (fs.compression == 'lz4' and lz4frame) else 'zstd'
    tmp = path + '.reindex.tmp'
    try:
        with open(tmp, 'wb') as out:
            w = McapWriter(out, compression=comp)
            w.start(profile=fs.profile or PROFILE, library='kamanbare-bag reindex')
            sids = {}
            cids = {}
            for sid, (name, enc, data) in fs.schemas.items():
                sids[sid] = w.register_schema(name, enc, data)
            for cid, ch in fs.channels.items():
                cids[cid] = w.register_channel(ch['topic'], ch['encoding'], sids.get(ch['schema_id'], 0),
                                               ch['metadata'])
            for log_time, pub_time, cid, data in _iter_file_messages(fs, None, None):
                w.add_message(cids[cid], log_time, data, pub_time, 0)
            for name, m in fs.metadata.items():
                if name != 'rosbag2':
                    w.add_metadata(name, m)
            w.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(meta)})
            w.finish()
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise BagError(f'cannot rewrite: {e.strerror or e} (the file is unchanged)', path=tmp) from None
        raise
    try:                                   # the rename itself is durable once the directory is synced
        dfd = os.open(os.path.dirname(path) or '.', os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def reindex(bag_dir: str, log=print) -> dict:
    """Rebuild metadata.yaml from the .mcap files of bag_dir; a truncated file (crash) is rewritten
    with a full summary, keeping every message up to the last complete chunk. Corrupt files are an
    error (nothing is silently dropped from the middle of a file)."""
    files = mcap_files(bag_dir)
    if not files:
        raise BagError('no <name>_<N>.mcap files to reindex', path=bag_dir)
    file_rows, topics = [], {}
    scans = []
    for path in files:
        fs = scan_mcap(path, strict=False)
        if fs.error is not None:
            if 'truncated' not in fs.error.reason:
                raise fs.error
            log(f'{path}: {fs.error.reason.split(";")[0]} at byte {fs.error.offset}; keeping {fs.count} messages '
                f'(bytes 0..{fs.good_until})')
            fs._needs_rewrite = True
        scans.append(fs)
    for fs in scans:
        for cid, ch in fs.channels.items():
            schema = fs.schemas.get(ch['schema_id'])
            t = topics.setdefault(ch['topic'], {
                'name': ch['topic'], 'type': schema[0] if schema else '',
                'qos': qos_from_yaml(ch['metadata'].get('offered_qos_profiles', '')),
                'type_hash': ch['metadata'].get('topic_type_hash', ''), 'count': 0})
            t['count'] += fs.topic_counts.get(cid, 0)
        file_rows.append({'path': os.path.basename(fs.path), 'start': fs.start, 'end': fs.end, 'count': fs.count})
    meta = bag_metadata(file_rows, list(topics.values()))
    for fs in scans:
        if getattr(fs, '_needs_rewrite', False):
            _rewrite(fs, fs.path, meta)
    try:
        write_metadata(bag_dir, meta)
    except OSError as e:
        raise BagError(f'cannot write {METADATA_FILE}: {e.strerror or e}', path=bag_dir) from None
    return meta


def _fmt_time(ns: int) -> str:
    s, frac = divmod(int(ns), 1_000_000_000)
    return time.strftime('%b %e %Y %H:%M:%S', time.localtime(s)) + f'.{frac:09d} ({s}.{frac:09d})'


def _fmt_size(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
        n /= 1024
    return str(n)


def verify_bag(bag_dir: str) -> BagReader:
    """Everything ``info`` checks: the metadata, every listed file's records (lengths, CRCs, footer and
    summary offsets) and that the metadata's counts are those of the files."""
    reader = BagReader(bag_dir)
    info = reader.info
    path = os.path.join(bag_dir, METADATA_FILE)
    if info['message_count'] != reader.message_count:
        raise BagError(f'message_count is {info["message_count"]} but the files hold {reader.message_count} '
                       f'messages (run: kamanbare-bag reindex {bag_dir})', path=path,
                       offset=_yaml_offset(_read_text(path), ('rosbag2_bagfile_information', 'message_count')))
    for t in info['topics_with_message_count']:
        name = t['topic_metadata']['name']
        held = reader.topics.get(name, {}).get('count', 0)
        if t['message_count'] != held:
            raise BagError(f'topic {name}: message_count is {t["message_count"]} but the files hold {held} '
                           f'(run: kamanbare-bag reindex {bag_dir})', path=path)
    return reader


def _read_text(path: str) -> str:
    try:
        with open(path, encoding='utf-8') as fh:
            return fh.read(MAX_METADATA_BYTES)
    except (OSError, UnicodeDecodeError):
        return ''


def format_info(bag_dir: str, verify: bool = True) -> str:
    """The ``ros2 bag info`` summary, from metadata.yaml, after :func:`verify_bag` (unless ``verify`` is False)."""
    info = verify_bag(bag_dir).info if verify else read_metadata(bag_dir)
    files = info['relative_file_paths']
    size = 0
    for rel in files:
        try:
            size += os.path.getsize(safe_member(bag_dir, rel))
        except OSError:
            raise BagError('file listed in metadata.yaml is missing', path=os.path.join(bag_dir, rel)) from None
    start = info.get('starting_time', {}).get('nanoseconds_since_epoch', 0)
    dur = info.get('duration', {}).get('nanoseconds', 0)
    lines = [
        f'Files:             {files[0] if files else ""}',
        *[f'                   {f}' for f in files[1:]],
        f'Bag size:          {_fmt_size(size)}',
        f'Storage id:        {info["storage_identifier"]}',
        f'ROS Distro:        {info.get("ros_distro", "")}',
        f'Duration:          {dur / 1e9:.9f}s',
        f'Start:             {_fmt_time(start)}',
        f'End:               {_fmt_time(start + dur)}',
        f'Messages:          {info["message_count"]}',
    ]
    topics = info['topics_with_message_count']
    for i, t in enumerate(topics):
        m = t['topic_metadata']
        head = 'Topic information: ' if i == 0 else '                   '
        lines.append(f'{head}Topic: {m["name"]} | Type: {m["type"]} | Count: {t["message_count"]} | '
                     f'Serialization Format: {m["serialization_format"]}')
    if not topics:
        lines.append('Topic information: ')
    lines.append('Service:           0')
    lines.append('Service information: ')
    return '\n'.join(lines)
