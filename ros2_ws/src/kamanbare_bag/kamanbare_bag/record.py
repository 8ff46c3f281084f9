"""``kamanbare-bag record``: raw subscriptions into a rosbag2 MCAP directory (thin rclpy glue)."""

from __future__ import annotations

import importlib
import re
import time

from . import bagformat as bf

# rclpy enum value -> rosbag2 v9 string
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown', 4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown', 4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown', 5: 'best_available'}


def qos_dict(q) -> dict:
    """rclpy QoSProfile -> rosbag2 v9 QoS dict."""
    return bf.qos_profile(
        history=_HISTORY.get(int(q.history), 'unknown'), depth=q.depth,
        reliability=_RELIABILITY.get(int(q.reliability), 'unknown'),
        durability=_DURABILITY.get(int(q.durability), 'unknown'),
        deadline_ns=q.deadline.nanoseconds, lifespan_ns=q.lifespan.nanoseconds,
        liveliness=_LIVELINESS.get(int(q.liveliness), 'unknown'),
        liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)


def rclpy_qos(d: dict):
    """rosbag2 v9 QoS dict -> rclpy QoSProfile (keep_last with the dict's depth)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(1, int(d.get('depth') or 1)),
        reliability=ReliabilityPolicy.RELIABLE if d.get('reliability') == 'reliable' else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if d.get('durability') == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


def import_type(type_name: str):
    """'sensor_msgs/msg/JointState' -> the Python class; BagError when not importable."""
    pkg, kind, name = bf.split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ImportError, AttributeError):
        raise bf.BagError(f'unknown message type {type_name} (no Python module {pkg}.{kind}.{name} '
                          'in this environment)') from None


class TopicSelection:
    def __init__(self, topics=(), all_topics=False, regex=None, exclude=None, include_hidden=False):
        self.topics = {t if t.startswith('/') else '/' + t for t in topics}
        self.all = all_topics
        self.regex = re.compile(regex) if regex else None
        self.exclude = re.compile(exclude) if exclude else None
        self.include_hidden = include_hidden

    def wants(self, name: str) -> bool:
        if self.exclude is not None and self.exclude.search(name):
            return False
        if name in self.topics:
            return True
        if not self.include_hidden and any(part.startswith('_') for part in name.split('/')):
            return False
        if self.all:
            return True
        return self.regex is not None and self.regex.search(name) is not None


class Recorder:
    def __init__(self, node, writer: bf.BagWriter, selection: TopicSelection, depth: int = 1000,
                 batch: int = 2000, log=print):
        self.node, self.writer, self.sel, self.depth, self.batch, self.log = node, writer, selection, depth, batch, log
        self.defs = bf.MsgDefinitions()
        self.subs: dict[str, object] = {}
        self.skipped: set[str] = set()
        self.count = 0
        self.last_batch = 0
        self.batches = 0
        self.drain_cpu = 0.0

    def discover(self):
        for name, types in self.node.get_topic_names_and_types():
            if name in self.subs or name in self.skipped or not self.sel.wants(name):
                continue
            infos = self.node.get_publishers_info_by_topic(name)
            if not infos:
                continue  # wait for a publisher: its QoS decides ours
            type_name = types[0]
            if len(types) > 1:
                self.log(f'warning: topic {name} has several types {types}; recording {type_name}')
            try:
                msg_type = import_type(type_name)
            except bf.BagError as e:
                self.log(f'warning: not recording {name}: {e}')
                self.skipped.add(name)
                continue
            try:
                schema = self.defs.full_text(type_name)
            except bf.BagError as e:
                self.log(f'warning: {name}: {e}; the bag will have no schema for it')
                schema = None
            offers = [qos_dict(i.qos_profile) for i in infos if i.topic_type == type_name]
            hashes = [str(i.topic_type_hash) for i in infos if i.topic_type == type_name]
            tid = self.writer.add_topic(name, type_name, schema, offers, hashes[0] if hashes else '')
            request = bf.adapt_request_to_offers(offers, self.depth)
            sub = None

            def callback(data, info, tid=tid):
                self._on_message(tid, data, info)

            sub = self.node.create_subscription(msg_type, name, callback, rclpy_qos(request), raw=True)
            self.subs[name] = (tid, sub)
            self.log(f"Subscribed to topic '{name}' ({type_name}, {request['reliability']}, "
                     f"{request['durability']})")

    def _on_message(self, tid, data, info):
        self.writer.write(tid, data, info['received_timestamp'] or time.time_ns(), info['source_timestamp'] or 0)
        self.count += 1 + self.drain()

    def drain(self) -> int:
        """Take what is queued on every subscription without a trip through the executor per message:
        one executor wake-up then records a whole batch (the executor costs ~100 us per callback)."""
        n = 0
        write = self.writer.write
        now = time.time_ns
        t0 = time.thread_time()
        for tid, sub in self.subs.values():
            take = sub.handle.take_message
            msg_type = sub.msg_type
            with sub.handle:
                for _ in range(self.batch):
                    got = take(msg_type, True)
                    if got is None:
                        break
                    data, info = got
                    write(tid, data, info['received_timestamp'] or now(), info['source_timestamp'] or 0)
                    n += 1
        self.last_batch = n
        self.batches += 1
        self.drain_cpu += time.thread_time() - t0
        return n


def main(args) -> int:
    import rclpy

    from kamanbare_common.node import run_node

    if not (args.all or args.topics or args.regex):
        raise bf.BagError('nothing to record: give topics, -a/--all or -e/--regex')
    out = args.output or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    selection = TopicSelection(args.topics, args.all, args.regex, args.exclude, args.include_hidden_topics)
    writer = bf.BagWriter(out, compression=args.compression, chunk_size=args.chunk_size,
                          max_bag_size=args.max_bag_size, max_bag_duration_ns=int(args.max_bag_duration * 1e9),
                          append=args.append, log=lambda m: print(f'continuing the bag: {m}', flush=True))
    if writer._prior_files:
        print(f'Continuing {out} after {len(writer._prior_files)} file(s) with {writer.message_count} messages '
              f'in a new file {writer.files[-1]["path"]}', flush=True)
    stop = []
    recorders = []
    t_start = time.thread_time()

    def make_node():
        node = rclpy.create_node(args.node_name)
        node.declare_parameter('flush_interval', float(args.flush_interval))
        flush_interval = node.get_parameter('flush_interval').value
        rec = Recorder(node, writer, selection, depth=args.qos_depth, log=lambda m: print(m, flush=True))
        recorders.append(rec)
        print(f'Recording to {out} (flush every {flush_interval:g} s, compression {args.compression})', flush=True)
        rec.discover()
        node.create_timer(args.discovery_interval, rec.discover)
        node.create_timer(flush_interval, writer.flush)
        return node

    def record(_node, executor, _signals):
        rec = recorders[0]
        while not stop and rclpy.ok():
            rec.last_batch = 0
            executor.spin_once(timeout_sec=0.1)
            if 0 < rec.last_batch < 200:  # light traffic: let a batch queue up in DDS, fewer wake-ups
                time.sleep(args.batch_sleep)

    # a signal only sets the flag (rclpy without its handlers), so it never interrupts a half-written
    # chunk; the bag is closed once run_node has ended, with further signals ignored (a terminal's
    # Ctrl-C and launch's forwarded SIGINT both arrive)
    try:
        return run_node(make_node, args.ros_args, 'kamanbare-bag', executor='single', loop=record,
                        on_signal=lambda: stop.append(True))
    finally:
        writer.close()
        print(f'Recorded {writer.message_count} messages on {sum(1 for t in writer.topics if t["count"])} topics '
              f'into {out}', flush=True)
        rec = recorders[0] if recorders else None
        if rec is not None and rec.count:
            print(f'Main thread CPU {time.thread_time() - t_start:.2f} s, of which taking+writing '
                  f'{rec.drain_cpu:.2f} s ({1e6 * rec.drain_cpu / rec.count:.1f} us/message) in {rec.batches} batches',
                  flush=True)


def add_arguments(p):
    p.add_argument('topics', nargs='*', help='topics to record')
    p.add_argument('-a', '--all', action='store_true', help='record every topic, also those appearing later')
    p.add_argument('-e', '--regex', help='record topics matching this regular expression')
    p.add_argument('-x', '--exclude', help='do not record topics matching this regular expression')
    p.add_argument('--include-hidden-topics', action='store_true')
    p.add_argument('-o', '--output', help='bag directory to create (default rosbag2_<date>-<time>)')
    p.add_argument('--append', action='store_true',
                   help='an existing output bag is continued in a new file (after a crash: its files are '
                        'reindexed first)')
    p.add_argument('-s', '--storage', default='mcap', choices=['mcap'], help='storage plugin (only mcap)')
    p.add_argument('--compression', default='none', choices=['none', 'zstd', 'lz4'],
                   help='MCAP chunk compression (default none)')
    p.add_argument('--chunk-size', type=int, default=1 << 20, help='MCAP chunk size in bytes')
    p.add_argument('--flush-interval', type=float, default=1.0,
                   help='close and write the open chunk at least this often, in s (crash safety; also the '
                        'ROS parameter flush_interval)')
    p.add_argument('-b', '--max-bag-size', type=int, default=0, help='split into a new file after this many bytes')
    p.add_argument('-d', '--max-bag-duration', type=float, default=0.0, help='split into a new file after this many s')
    p.add_argument('--qos-depth', type=int, default=10000, help='subscription queue depth (keep last)')
    p.add_argument('--batch-sleep', type=float, default=0.002,
                   help='under load, pause this many s between batches (fewer wake-ups; queue depth must hold '
                        'rate x pause messages)')
    p.add_argument('--discovery-interval', type=float, default=0.5, help='how often to look for new topics, s')
    p.add_argument('--node-name', default='kamanbare_bag_recorder')
