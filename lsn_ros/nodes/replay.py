"""``replay``: publish a recorded bag's tactile event packets (and labels) as live topics,
at the recorded pace or ×``rate``, for demos, tests and benchmarks.

The event messages are published as the bag's serialized CDR bytes (no decode, no copy:
rclpy and rosbags produce the same CDR), so replay runs far faster than a node consumes.

Topics (relative names, remappable):

* out ``tactile/events`` (``sensor_msgs/PointCloud2``): the bag's event topic
* out ``tactile/label`` (``std_msgs/String``): the bag's labels at their recorded times
  (README "Bags": a label message marks a grasp window's start)
* out ``grasp_active`` (``std_msgs/Bool``): True at each window start, False at its end
  (so a classifier in ``grasp_mode:=topic`` follows the recorded windows)

* out ``/clock`` (``rosgraph_msgs/Clock``, only with ``publish_clock:=true``): the bag
  time of the playback, every ``clock_period_s`` of bag time and before each message that
  is due later than that, so nodes can run with ``use_sim_time:=true``

**No start is lost by default.** Before the first message replay waits until
``tactile/events`` has ``wait_subscribers`` (1) *matched* subscriptions (the DDS writer
has matched the readers, ``get_subscription_count``), then ``start_delay_s`` (0.5 s) more:
discovery is two-sided, and a subscriber whose side has not matched the writer yet drops
what arrives (a BEST_EFFORT reader for good; a RELIABLE one gets it again only from the
writer's history). The events publisher is RELIABLE with KEEP_LAST ``depth`` (1000 packets,
1 s of a 1 kHz sensor) so a RELIABLE subscriber that falls behind at the start gets the
packets resent. No subscriber within ``wait_timeout_s`` is an error: one line on stderr,
exit code 2. ``wait_subscribers:=0`` publishes at once (a start may be lost). After the
last message replay stays up until every RELIABLE subscriber acknowledged everything (at
most ``linger_s``; a warning says when one did not), so the end is not lost either.

The node exits (code 0) when the bag is done, unless ``loop``.
"""
from __future__ import annotations

from dataclasses import dataclass
import sys
import threading
import time
from typing import Any

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Bool, String

from lsn_ros.nodes.common import Param, StartupError, config_from, declare, main_for, \
    output_qos

PARAMS = (
    Param('bag', '', 'the rosbag2 bag (folder, sqlite3 or mcap) to replay', read_only=True),
    Param('events_topic', '', 'event topic inside the bag (empty = /tactile/events or '
          'the only sensor_msgs/PointCloud2 topic)', read_only=True),
    Param('label_topic', '', 'label topic inside the bag (empty = /tactile/label)',
          read_only=True),
    Param('rate', 1.0, 'playback speed factor; 0 = as fast as possible', read_only=True,
          lo=0.0, hi=1e6),
    Param('loop', False, 'start over at the end', read_only=True),
    Param('wait_subscribers', 1, 'wait until tactile/events has this many matched '
          'subscribers before the first message (0 = publish at once: a start may be lost)',
          read_only=True, lo=0, hi=1000),
    Param('wait_label_subscribers', 0, 'also wait until tactile/label has this many '
          'subscribers', read_only=True, lo=0, hi=1000),
    Param('wait_grasp_subscribers', 0, 'also wait until grasp_active has this many '
          'subscribers (a classifier in grasp_mode topic)', read_only=True, lo=0, hi=1000),
    Param('wait_timeout_s', 30.0, 'give up waiting for subscribers after this long: an '
          'error, exit code 2', read_only=True, lo=0.0, hi=3600.0),
    Param('start_delay_s', 0.5, 'pause after the subscribers matched, before the first '
          'message (the subscriber side of DDS discovery completes too)',
          read_only=True, lo=0.0, hi=3600.0),
    Param('linger_s', 1.0, 'after the last message, wait at most this long until every '
          'reliable subscriber acknowledged everything', read_only=True, lo=0.0, hi=3600.0),
    Param('publish_clock', False, 'publish the bag time on /clock (rosgraph_msgs/Clock) '
          'so nodes can run with use_sim_time', read_only=True),
    Param('clock_period_s', 0.01, 'with publish_clock: publish /clock at least every this '
          'much bag time', read_only=True, lo=1e-4, hi=60.0),
    Param('depth', 1000, 'publisher history depth', read_only=True, lo=1, hi=1000000),
)


@dataclass(frozen=True)
class ReplayConfig:
    """The replay node's parameters (see ``PARAMS`` for meaning, units and defaults)."""

    bag: str
    events_topic: str
    label_topic: str
    rate: float
    loop: bool
    wait_subscribers: int
    wait_label_subscribers: int
    wait_grasp_subscribers: int
    wait_timeout_s: float
    start_delay_s: float
    linger_s: float
    publish_clock: bool
    clock_period_s: float
    depth: int


def load_bag(path: str, events_topic: str = '', label_topic: str = ''
             ) -> tuple[list[tuple[int, bytes]], list[tuple[int, int, str]]]:
    """Read a bag into ``(events, windows)``.

    Returns:
        events: ``[(t_ns, cdr_bytes)]`` of the event topic in bag-time order.
        windows: ``[(start_ns, end_ns, label)]`` grasp windows by the label-topic
            convention of :mod:`lsn_ros.data.bags` (README "Bags").

    Raises:
        StartupError: no such bag, no / several PointCloud2 topics, unreadable bag.
    """
    from pathlib import Path

    from lsn_ros.data import bags
    p = Path(path)
    if not path or not p.exists():
        raise StartupError(f'bag {path!r} not found (set -p bag:=PATH)')
    try:
        topics: dict[str, str] = {}
        for topic, msgtype, _, _ in bags.iter_raw_messages(p):
            topics.setdefault(topic, msgtype)
        pcs = sorted(t for t, m in topics.items() if m == bags.POINTCLOUD2)
        topic = events_topic or (bags.EVENT_TOPIC if bags.EVENT_TOPIC in pcs else
                                 (pcs[0] if len(pcs) == 1 else ''))
        if topic not in pcs:
            raise StartupError(f'bag {path}: no PointCloud2 event topic {topic or ""!r} '
                               f'(PointCloud2 topics: {pcs or "none"}); set '
                               '-p events_topic:=...')
        events = [(int(t), bytes(raw)) for _, _, t, raw in bags.iter_raw_messages(p, [topic])]
        label_topic = label_topic or bags.LABEL_TOPIC
        windows = []
        if label_topic in topics:
            end_default = events[-1][0] + 1 if events else 0
            for w in bags.read_windows(p, label_topic=label_topic):
                windows.append((int(w.start_ns), int(w.end_ns if w.end_ns is not None
                                                     else end_default), str(w.label)))
    except bags.BagError as exc:
        raise StartupError(str(exc)) from exc
    return events, windows


class ReplayNode(Node):
    """Publishes one bag's event packets, labels and grasp windows as live topics (see
    the module docstring); ``load_bag`` refuses a bag it cannot replay."""

    def __init__(self, **kwargs: Any):
        super().__init__('replay', **kwargs)
        self.config = config_from(ReplayConfig, declare(self, PARAMS))
        self.events, self.windows = load_bag(self.config.bag, self.config.events_topic,
                                             self.config.label_topic)
        qos = output_qos(self.config.depth)
        self.pub_events = self.create_publisher(PointCloud2, 'tactile/events', qos)
        self.pub_label = self.create_publisher(String, 'tactile/label', output_qos(100))
        self.pub_grasp = self.create_publisher(Bool, 'grasp_active', output_qos(100))
        # rclcpp's ClockQoS (what ros2 bag play --clock uses): depth 1, best effort
        self.pub_clock = self.create_publisher(
            Clock, '/clock', QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                        reliability=ReliabilityPolicy.BEST_EFFORT)
        ) if self.config.publish_clock else None
        self._clock_ns: int | None = None
        self.done = Future()
        self.exit_code = 0
        self.published = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, name='replay', daemon=True)
        self._thread.start()
        self.get_logger().info(f'{self.config.bag}: {len(self.events)} event packets, '
                               f'{len(self.windows)} windows, rate {self.config.rate:g}')

    def _timeline(self) -> list[tuple[int, int, Any]]:
        """Every message to send, ``(t_ns, order, payload)`` sorted by time; at equal
        times: grasp end, label, grasp start, then events."""
        items: list[tuple[int, int, Any]] = []
        for start, end, label in self.windows:
            items.append((start, 1, ('label', label)))
            items.append((start, 2, ('grasp', True)))
            items.append((end, 0, ('grasp', False)))
        items += [(t, 3, raw) for t, raw in self.events]
        items.sort(key=lambda it: (it[0], it[1]))
        return items

    def _wait_for_subscribers(self) -> bool:
        """Wait for the configured matched subscribers; False on timeout or stop."""
        cfg = self.config
        deadline = time.monotonic() + cfg.wait_timeout_s
        waits = ((self.pub_events, cfg.wait_subscribers),
                 (self.pub_label, cfg.wait_label_subscribers),
                 (self.pub_grasp, cfg.wait_grasp_subscribers))
        while any(pub.get_subscription_count() < n for pub, n in waits):
            if self._stop.is_set():
                return False
            if time.monotonic() >= deadline:
                missing = ', '.join(
                    f'{pub.topic_name} has {pub.get_subscription_count()} of {n}'
                    for pub, n in waits if pub.get_subscription_count() < n)
                print(f'replay: no subscriber within wait_timeout_s={cfg.wait_timeout_s:g} s '
                      f'({missing}); start the consumer first, or set -p '
                      'wait_subscribers:=0 to publish anyway', file=sys.stderr, flush=True)
                self.exit_code = 2
                return False
            time.sleep(0.01)
        return True

    def _publish_clock(self, t_ns: int) -> None:
        if self.pub_clock is None or (self._clock_ns is not None and t_ns <= self._clock_ns):
            return
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
        self.pub_clock.publish(msg)
        self._clock_ns = int(t_ns)

    def _sleep_until(self, due: float, stream_at: Any) -> bool:
        """Sleep until ``perf_counter() >= due``, publishing /clock meanwhile (every
        ``clock_period_s`` of bag time, ``stream_at(wall)`` maps wall time to bag ns);
        False if stopped."""
        step = self.config.clock_period_s / max(self.config.rate, 1e-9)
        while True:
            delay = due - time.perf_counter()
            if delay <= 0:
                return not self._stop.is_set()
            if self.pub_clock is None:
                return not self._stop.wait(delay)
            if self._stop.wait(min(delay, step)):
                return False
            self._publish_clock(stream_at(min(time.perf_counter(), due)))

    def _play(self) -> None:
        cfg = self.config
        items = self._timeline()
        if not self._wait_for_subscribers():
            self._finish()
            return
        if items:
            self._publish_clock(items[0][0])
        if self._stop.wait(cfg.start_delay_s):
            return
        period_ns = int(cfg.clock_period_s * 1e9)
        while not self._stop.is_set() and items:
            t_first = items[0][0]
            wall0 = time.perf_counter()

            def stream_at(wall: float) -> int:
                return t_first + int((wall - wall0) * cfg.rate * 1e9)

            for t, _, payload in items:
                if self._stop.is_set():
                    return
                if cfg.rate > 0 and not self._sleep_until(
                        wall0 + (t - t_first) * 1e-9 / cfg.rate, stream_at):
                    return
                if self.pub_clock is not None and (
                        self._clock_ns is None or t - self._clock_ns >= period_ns):
                    self._publish_clock(t)
                if isinstance(payload, bytes):
                    self.pub_events.publish(payload)
                    self.published += 1
                elif payload[0] == 'label':
                    self.pub_label.publish(String(data=payload[1]))
                else:
                    self.pub_grasp.publish(Bool(data=payload[1]))
            if not cfg.loop:
                break
            self._clock_ns = None  # a new lap starts the bag time over
        if items:
            self._publish_clock(items[-1][0])
        if self._linger():
            self._finish()

    def _linger(self) -> bool:
        """After the last message: wait (at most ``linger_s``) until every RELIABLE
        subscriber acknowledged everything, then give best-effort ones a short moment;
        warn if some did not. False if stopped."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + self.config.linger_s
        for pub in (self.pub_events, self.pub_label, self.pub_grasp):
            left = deadline - time.monotonic()
            if left <= 0 or not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                self.get_logger().warn(
                    f'{pub.topic_name}: not every reliable subscriber acknowledged all '
                    f'messages within linger_s={self.config.linger_s:g} s; they may miss '
                    'the end of the bag')
                break
        return not self._stop.wait(max(0.0, min(0.1, deadline - time.monotonic())))

    def _finish(self) -> None:
        if not self.done.done():
            self.done.set_result(True)

    def shutdown(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    return main_for(ReplayNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
