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

The node exits (code 0) when the bag is done, unless ``loop``.
"""
from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Any

from rclpy.node import Node
from rclpy.task import Future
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
    Param('wait_subscribers', 0, 'wait until tactile/events has this many subscribers '
          'before starting', read_only=True, lo=0, hi=1000),
    Param('wait_label_subscribers', 0, 'also wait until tactile/label has this many '
          'subscribers', read_only=True, lo=0, hi=1000),
    Param('wait_grasp_subscribers', 0, 'also wait until grasp_active has this many '
          'subscribers (a classifier in grasp_mode topic)', read_only=True, lo=0, hi=1000),
    Param('wait_timeout_s', 30.0, 'give up waiting for subscribers after this long '
          '(start anyway)', read_only=True, lo=0.0, hi=3600.0),
    Param('start_delay_s', 0.5, 'pause after discovery before the first message',
          read_only=True, lo=0.0, hi=3600.0),
    Param('linger_s', 1.0, 'stay up this long after the last message (so reliable '
          'subscribers get everything)', read_only=True, lo=0.0, hi=3600.0),
    Param('depth', 1000, 'publisher history depth', read_only=True, lo=1, hi=1000000),
)


@dataclass(frozen=True)
class ReplayConfig:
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
    def __init__(self, **kwargs: Any):
        super().__init__('replay', **kwargs)
        self.config = config_from(ReplayConfig, declare(self, PARAMS))
        self.events, self.windows = load_bag(self.config.bag, self.config.events_topic,
                                                self.config.label_topic)
        qos = output_qos(self.config.depth)
        self.pub_events = self.create_publisher(PointCloud2, 'tactile/events', qos)
        self.pub_label = self.create_publisher(String, 'tactile/label', output_qos(100))
        self.pub_grasp = self.create_publisher(Bool, 'grasp_active', output_qos(100))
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

    def _play(self) -> None:
        cfg = self.config
        deadline = time.monotonic() + cfg.wait_timeout_s
        waits = ((self.pub_events, cfg.wait_subscribers),
                 (self.pub_label, cfg.wait_label_subscribers),
                 (self.pub_grasp, cfg.wait_grasp_subscribers))
        while not self._stop.is_set() and time.monotonic() < deadline and \
                any(pub.get_subscription_count() < n for pub, n in waits):
            time.sleep(0.02)
        if self._stop.wait(cfg.start_delay_s):
            return
        items = self._timeline()
        while not self._stop.is_set() and items:
            t_first = items[0][0]
            wall0 = time.perf_counter()
            for t, _, payload in items:
                if self._stop.is_set():
                    return
                if cfg.rate > 0:
                    due = wall0 + (t - t_first) * 1e-9 / cfg.rate
                    delay = due - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                if isinstance(payload, bytes):
                    self.pub_events.publish(payload)
                    self.published += 1
                elif payload[0] == 'label':
                    self.pub_label.publish(String(data=payload[1]))
                else:
                    self.pub_grasp.publish(Bool(data=payload[1]))
            if not cfg.loop:
                break
        if not self._stop.wait(cfg.linger_s) and not self.done.done():
            self.done.set_result(True)

    def shutdown(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    return main_for(ReplayNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
