"""foxglove_bridge node: the graph's topics over the Foxglove WebSocket protocol (``foxglove-sdk``).

Foxglove (the app, or any client of the published protocol ``foxglove.websocket.v1``) connects to
``ws://127.0.0.1:8765`` and sees every topic of the graph as a channel: message encoding ``cdr``,
schema encoding ``ros2msg`` with the full concatenated message definition, the same text the bag
recorder writes into MCAP (:class:`kamanbare_bag.bagformat.MsgDefinitions`). Messages are
passed on as the CDR bytes DDS delivered (raw subscriptions): nothing is decoded or re-encoded.

* A ROS subscription exists only while some Foxglove client subscribes to its channel, so
  unwatched topics cost nothing; the subscription's QoS follows the publishers' offers as the
  recorder's does (transient local publishers such as ``robot_description`` and ``/tf_static`` give
  a transient local subscription, kept for the node's lifetime; its last message is sent again
  whenever a client subscribes, so every client gets the URDF and the static transforms).
* One executor wake-up passes on every message queued on every subscription (as the recorder does),
  not one callback per message.
* Read-only: the server advertises no client-publish, parameter or service capability, so a
  Foxglove client can watch but not command the robot (commands go through Communication, with its
  token). It binds 127.0.0.1 by default; like the DDS domain it exposes every topic to whoever can
  reach it, so do not bind it to a network you do not trust.
* Per client the SDK queues at most ``message_backlog_size`` messages (the oldest data message is
  dropped when it is full; a client whose control queue fills is disconnected).
"""

from __future__ import annotations

import collections
import pathlib
import re
import sys
import threading
import time

from kamanbare_bag import bagformat as bf
from kamanbare_bag.record import import_type, qos_dict, rclpy_qos


class Subscriptions:
    """Which channels Foxglove clients watch: counts per topic, filled from the SDK's threads."""

    def __init__(self):
        self.lock = threading.Lock()
        self.count = collections.Counter()
        self.new: set = set()          # topics a client just subscribed to (latched ones are replayed)

    def on_subscribe(self, client, channel):
        with self.lock:
            self.count[channel.topic] += 1
            self.new.add(channel.topic)

    def on_unsubscribe(self, client, channel):
        with self.lock:
            if self.count[channel.topic] > 0:
                self.count[channel.topic] -= 1

    def take(self):
        with self.lock:
            new, self.new = self.new, set()
            return {t for t, n in self.count.items() if n > 0}, new


def make_bridge_node():
    import foxglove
    from foxglove.websocket import ServerListener
    from rclpy.node import Node

    from kamanbare_common.params import declare

    class Listener(ServerListener):
        def __init__(self, subs: Subscriptions):
            self.subs = subs

        def on_subscribe(self, client, channel):
            self.subs.on_subscribe(client, channel)

        def on_unsubscribe(self, client, channel):
            self.subs.on_unsubscribe(client, channel)

    class FoxgloveBridge(Node):
        def __init__(self):
            super().__init__('foxglove_bridge')
            p = lambda *a, **k: declare(self, *a, **k)
            host = p('host', '127.0.0.1', 'address the Foxglove WebSocket server binds')
            port = p('port', 8765, 'Foxglove WebSocket port (0 = any free port; see port_file)', 0, 65535)
            self.port_file = p('port_file', '', 'if set, the bound port is written to this file')
            exclude = p('exclude', '', 'regular expression of topics not to bridge (empty: none)')
            self.depth = p('depth', 200, 'queue depth of each ROS subscription (keep last)', 1, 100000)
            backlog = p('message_backlog_size', 256, 'messages queued per Foxglove client', 1, 100000)
            discovery_s = p('discovery_interval_s', 1.0, 'how often to look for new topics [s]', 0.05, 60.0)
            self.exclude = re.compile(exclude) if exclude else None
            self.defs = bf.MsgDefinitions()
            self.channels: dict = {}         # topic -> (foxglove Channel, msg type, type name)
            self.ros_subs: dict = {}         # topic -> (subscription, latched)
            self.latched_last: dict = {}     # topic -> (bytes, receive time) of latched topics
            self.skipped: set = set()
            self.replays: dict = {}          # latched topic -> when to send its last message again
            self.subs = Subscriptions()
            self.sent = 0
            self.fox = foxglove.Context()
            self.server = foxglove.start_server(
                name='kamanbare', host=host, port=port, capabilities=[], server_listener=Listener(self.subs),
                context=self.fox, message_backlog_size=backlog)
            self.port = self.server.port
            if self.port_file:
                tmp = pathlib.Path(self.port_file + '.tmp')
                tmp.parent.mkdir(parents=True, exist_ok=True)
                tmp.write_text(f'{self.port}\n')
                tmp.replace(self.port_file)
            self.discover()
            self.create_timer(discovery_s, self.discover)
            self.create_timer(0.05, self.drain)      # new client subscriptions take effect within 50 ms
            self.get_logger().info(f'Foxglove WebSocket server on ws://{host}:{self.port} '
                                   f'({len(self.channels)} topics so far; read-only)')

        # ---- channels ------------------------------------------------------------------------
        def discover(self):
            for name, types in self.get_topic_names_and_types():
                if name in self.channels or name in self.skipped:
                    continue
                if self.exclude is not None and self.exclude.search(name):
                    self.skipped.add(name)
                    continue
                type_name = types[0]
                if not self._offers(name, type_name):
                    continue            # wait for a publisher: its QoS decides the subscription's
                try:
                    msg_type = import_type(type_name)
                    schema = self.defs.full_text(type_name)
                except bf.BagError as e:
                    self.get_logger().warning(f'not bridging {name}: {e}')
                    self.skipped.add(name)
                    continue
                channel = foxglove.Channel(
                    name, message_encoding='cdr', context=self.fox,
                    schema=foxglove.Schema(name=type_name, encoding='ros2msg', data=schema.encode()))
                self.channels[name] = (channel, msg_type, type_name)
            self._reconcile()

        def _offers(self, name, type_name):
            return [qos_dict(i.qos_profile) for i in self.get_publishers_info_by_topic(name)
                    if i.topic_type == type_name]

        def _reconcile(self):
            wanted, new = self.subs.take()
            for name, (_channel, msg_type, type_name) in self.channels.items():
                have = self.ros_subs.get(name)
                offers = self._offers(name, type_name) if have is None else None
                latched = have[1] if have is not None else bool(offers) and all(
                    o.get('durability') == 'transient_local' for o in offers)
                if have is None and (name in wanted or latched) and (offers or name in wanted):
                    request = bf.adapt_request_to_offers(offers, self.depth)
                    sub = self.create_subscription(msg_type, name, lambda data, info, n=name: self._on_message(
                        n, data, info), rclpy_qos(request), raw=True)
                    self.ros_subs[name] = (sub, latched)
                elif have is not None and not have[1] and name not in wanted:
                    self.destroy_subscription(have[0])
                    del self.ros_subs[name]
                if name in new and self.ros_subs.get(name, (None, False))[1]:
                    # sent again now and once more a little later: the SDK may report a subscription
                    # before it routes messages to it
                    self.replays[name] = [time.monotonic(), time.monotonic() + 0.5]
            now = time.monotonic()
            for name, due in list(self.replays.items()):
                if due[0] <= now:
                    due.pop(0)
                    if name in self.latched_last:     # (not yet received: it goes out when it arrives)
                        data, t = self.latched_last[name]
                        self.channels[name][0].log(data, log_time=t)
                        self.sent += 1
                if not due:
                    del self.replays[name]

        # ---- messages ------------------------------------------------------------------------
        def _log(self, name, data, info):
            t = info.get('received_timestamp') or time.time_ns()
            if self.ros_subs[name][1]:
                self.latched_last[name] = (data, t)
            self.channels[name][0].log(data, log_time=t)
            self.sent += 1

        def _on_message(self, name, data, info):
            """One executor wake-up: this message, then whatever else has queued on every subscription."""
            if name in self.ros_subs:
                self._log(name, data, info)
            self.drain()

        def drain(self):
            if self.subs.new or self.replays:
                self._reconcile()
            for name, (sub, _latched) in list(self.ros_subs.items()):
                take = sub.handle.take_message
                with sub.handle:
                    for _ in range(self.depth):
                        got = take(sub.msg_type, True)
                        if got is None:
                            break
                        self._log(name, *got)

        def destroy_node(self):
            try:
                self.server.stop()
            finally:
                super().destroy_node()

    return FoxgloveBridge


def main(args=None):
    from kamanbare_common.node import run_node
    try:
        cls = make_bridge_node()
    except ImportError as e:
        print(f'foxglove_bridge: {e} (pip install the pinned requirements.txt: foxglove-sdk)', file=sys.stderr)
        return 2
    # RuntimeError: the port is taken, or cannot be bound
    return run_node(cls, args, 'foxglove_bridge', executor='single', errors=(RuntimeError,))


if __name__ == '__main__':
    sys.exit(main())
