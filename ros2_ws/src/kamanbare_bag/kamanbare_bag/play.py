"""``kamanbare-bag play``: republish a bag with its original timing (thin rclpy glue).

The whole bag is validated (every file scanned, every chunk CRC checked, every message type
imported) before the first message is published, so a bad bag never half-plays.
"""

from __future__ import annotations

import argparse
from array import array
import re
import sys
import threading
import time

from . import bagformat as bf
from .record import import_type, rclpy_qos


class Timebase:
    """Maps bag time (ns) to wall time (perf_counter s) with a rate, pausable."""

    def __init__(self, bag_start: int, rate: float):
        self.rate = rate
        self.lock = threading.Lock()
        self.paused = False
        self.reset(bag_start)

    def reset(self, bag_start: int):
        with self.lock:
            self.anchor_bag = bag_start
            self.anchor_wall = time.perf_counter()

    def bag_now(self) -> int:
        with self.lock:
            if self.paused:
                return self.anchor_bag
            return self.anchor_bag + int((time.perf_counter() - self.anchor_wall) * 1e9 * self.rate)

    def wall_for(self, bag_t: int) -> float:
        return self.anchor_wall + (bag_t - self.anchor_bag) * 1e-9 / self.rate

    def set_paused(self, paused: bool) -> bool:
        """Returns True if the state changed."""
        with self.lock:
            if paused == self.paused:
                return False
            now = time.perf_counter()
            if paused:
                self.anchor_bag += int((now - self.anchor_wall) * 1e9 * self.rate)
            self.anchor_wall = now
            self.paused = paused
            return True


def select_topics(reader: bf.BagReader, topics, regex, exclude) -> list[str]:
    wanted = {t if t.startswith('/') else '/' + t for t in topics or ()}
    rx = re.compile(regex) if regex else None
    ex = re.compile(exclude) if exclude else None
    unknown = wanted - set(reader.topics)
    if unknown:
        raise bf.BagError(f'topics not in the bag: {", ".join(sorted(unknown))}', path=reader.dir)
    out = []
    for name in reader.topics:
        if wanted or rx:
            if name not in wanted and not (rx and rx.search(name)):
                continue
        if ex and ex.search(name):
            continue
        out.append(name)
    return out


def parse_remaps(items) -> dict:
    out = {}
    for item in items or ():
        if ':=' not in item:
            raise bf.BagError(f'remap {item!r} is not of the form FROM:=TO')
        a, b = item.split(':=', 1)
        out[a if a.startswith('/') else '/' + a] = b
    return out


def percentile(values, q: float) -> float:
    if not values:
        return float('nan')
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


def main(args) -> int:
    # --- everything that can fail on bad input, before any ROS entity exists
    reader = bf.BagReader(args.bag)
    names = select_topics(reader, args.topics, args.regex, args.exclude)
    if not names:
        raise bf.BagError('no topics to play', path=args.bag)
    types = {}
    for name in names:
        t = reader.topics[name]
        try:
            types[name] = import_type(t['type'])
        except bf.BagError as e:
            raise bf.BagError(f'topic {name}: {e.reason}', path=t['file']) from None
    remaps = parse_remaps(args.remap)
    start_ns = reader.start + int(args.start_offset * 1e9)
    if args.rate <= 0:
        raise bf.BagError('--rate must be > 0')

    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool, Trigger

    from kamanbare_common.node import run_node

    stop = threading.Event()
    pubs = {}
    clock_pubs = []
    tb = Timebase(start_ns, args.rate)
    tb.set_paused(args.start_paused)
    played = 0
    elapsed = 0.0
    errors = array('d')

    def announce(paused):
        print('Paused' if paused else 'Resumed', flush=True)

    def make_node():
        node = rclpy.create_node(args.node_name)
        for name in names:
            qos = bf.adapt_offer_to_recorded(reader.topics[name]['qos'], args.qos_depth)
            pubs[name] = node.create_publisher(types[name], remaps.get(name, name), rclpy_qos(qos))
        if args.clock:
            clock_pubs.append(node.create_publisher(Clock, '/clock',
                                                    QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)))

        def srv_set_paused(req, resp):
            changed = tb.set_paused(bool(req.data))
            resp.success = True
            resp.message = ('paused' if req.data else 'playing') + ('' if changed else ' (unchanged)')
            if changed:
                announce(req.data)
            return resp

        def srv_toggle(req, resp):
            tb.set_paused(not tb.paused)
            announce(tb.paused)
            resp.success, resp.message = True, 'paused' if tb.paused else 'playing'
            return resp

        node.create_service(SetBool, '~/set_paused', srv_set_paused)
        node.create_service(Trigger, '~/toggle_paused', srv_toggle)
        return node

    def play(_node, executor, _signals):
        nonlocal played, elapsed
        clock_pub = clock_pubs[0] if clock_pubs else None
        spinner = keyboard = None
        try:
            def spin():
                while not stop.is_set():
                    executor.spin_once(timeout_sec=0.05)

            spinner = threading.Thread(target=spin, name='spin', daemon=True)
            spinner.start()
            keyboard = (_Keyboard(lambda: (tb.set_paused(not tb.paused), announce(tb.paused))) if args.keyboard
                        else None)

            def publish_clock():
                if clock_pub is not None:
                    c = Clock()
                    t = tb.bag_now()
                    c.clock.sec, c.clock.nanosec = divmod(t, 1_000_000_000)
                    clock_pub.publish(c)

            # --- wait for subscribers / delay (with the clock at the start time)
            deadline = time.monotonic() + max(args.wait_for_subscribers, 0.0)
            while args.wait_for_subscribers > 0 and not stop.is_set() and time.monotonic() < deadline:
                if all(p.get_subscription_count() > 0 for p in pubs.values()):
                    break
                time.sleep(0.02)
            deadline = time.monotonic() + args.delay
            while not stop.is_set() and time.monotonic() < deadline:
                time.sleep(0.01)
            period = 1.0 / args.clock if args.clock else None
            spin_window = args.spin_window * 1e-3
            print(f'Playing {args.bag}: {len(names)} topics, rate {args.rate:g}'
                  + (f', /clock at {args.clock:g} Hz' if args.clock else ''), flush=True)
            t_play = time.perf_counter()
            while not stop.is_set():
                tb.reset(start_ns)
                if tb.paused:
                    tb.set_paused(False)
                    tb.set_paused(True)
                publish_clock()
                next_clock = time.perf_counter() + period if period else float('inf')
                for name, data, t, _pub_t in reader.messages(topics=set(names), start_ns=start_ns):
                    while True:
                        if stop.is_set():
                            break
                        now = time.perf_counter()
                        if now >= next_clock:
                            publish_clock()
                            next_clock = max(next_clock + period, now)
                        if tb.paused:
                            time.sleep(min(0.01, period or 0.01))
                            continue
                        target = tb.wall_for(t)
                        d = min(target, next_clock) - now
                        if target <= now:
                            break
                        if d > spin_window:
                            time.sleep(min(d - spin_window, 0.05))
                    if stop.is_set():
                        break
                    pubs[name].publish(data)
                    errors.append(time.perf_counter() - target)
                    played += 1
                if not args.loop:
                    break
            publish_clock()
            elapsed = time.perf_counter() - t_play
            for p in pubs.values():
                if p.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                    p.wait_for_all_acked(Duration(seconds=2))
        finally:
            stop.set()
            if spinner is not None:
                spinner.join(2)
            if keyboard is not None:
                keyboard.close()
            executor.shutdown()

    # a signal only sets the stop flag (rclpy without its handlers); later ones are ignored
    try:
        return run_node(make_node, args.ros_args, 'kamanbare-bag', executor='single', loop=play,
                        on_signal=stop.set)
    finally:
        if played:
            e = [x * 1e3 for x in errors]
            print(f'Played {played} messages in {elapsed:.3f} s; publish timing error '
                  f'p50 {percentile(e, 50):.3f} ms, p99 {percentile(e, 99):.3f} ms, max {max(e):.3f} ms', flush=True)
        else:
            print('Played 0 messages', flush=True)


class _Keyboard:
    """Space toggles pause when stdin is a terminal."""

    def __init__(self, toggle):
        self.fd = None
        if not sys.stdin.isatty():
            return
        import termios
        import tty
        self.fd = sys.stdin.fileno()
        self.saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        self.toggle = toggle
        print('Press SPACE to pause/resume', flush=True)
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self):
        import os
        import select
        while self.fd is not None:
            r, _, _ = select.select([self.fd], [], [], 0.1)
            if r and self.fd is not None and os.read(self.fd, 1) == b' ':
                self.toggle()

    def close(self):
        if self.fd is not None:
            import termios
            fd, self.fd = self.fd, None
            termios.tcsetattr(fd, termios.TCSADRAIN, self.saved)


def add_arguments(p):
    p.add_argument('bag', help='bag directory')
    p.add_argument('-r', '--rate', type=float, default=1.0, help='rate factor (2 = twice as fast)')
    p.add_argument('--start-offset', type=float, default=0.0, help='start this many s into the bag')
    p.add_argument('-l', '--loop', action='store_true', help='play again and again until stopped')
    p.add_argument('--topics', nargs='+', help='play only these topics')
    p.add_argument('-e', '--regex', help='play only topics matching this regular expression')
    p.add_argument('-x', '--exclude', help='do not play topics matching this regular expression')
    p.add_argument('-m', '--remap', nargs='+', metavar='FROM:=TO', help='publish topic FROM on TO')
    p.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0, metavar='HZ',
                   help='publish /clock from the bag time at HZ (default 40 when given)')
    p.add_argument('-p', '--start-paused', action='store_true',
                   help='start paused (resume with ~/set_paused or ~/toggle_paused, or SPACE)')
    p.add_argument('--keyboard', action=argparse.BooleanOptionalAction, default=True,
                   help='SPACE pauses/resumes when stdin is a terminal (--no-keyboard to disable)')
    p.add_argument('--qos-depth', type=int, default=100, help='publisher queue depth (at least the recorded one)')
    p.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                   help='before playing, wait up to S s until every topic has a subscriber')
    p.add_argument('--delay', type=float, default=0.0, help='sleep this many s before playing')
    p.add_argument('--spin-window', type=float, default=0.5, metavar='MS',
                   help='busy-wait the last MS ms before a message for precise timing')
    p.add_argument('--node-name', default='kamanbare_bag_player')

