r"""``perception``: the classifier and the slip detector in ONE process.

    ros2 run lsn_ros perception --ros-args --params-file classifier.yaml \
        --params-file slip_detector.yaml -r tactile/events:=/hand/tactile/events
    lsn-ros run perception --ros-args -p classifier:grasp_mode:=topic

Both nodes keep their own names (``classifier``, ``slip_detector``), topics, services,
parameters and ``/diagnostics`` status, exactly as the separate executables: a params
file keyed ``/**/classifier`` / ``/**/slip_detector`` applies to its node, a plain
``-p name:=value`` or ``-r from:=to`` to both, and ``-p <node>:name:=value`` /
``-r <node>:from:=to`` to one. They share one executor thread, and torch and the rest
of the Python stack are loaded once (about half the memory of two processes). One
executor thread takes both nodes' messages; each node decides on its own worker thread
(or inline, ``inline_decisions``). Under heavy CPU load that thread can fall behind more
than two processes would: raise ``grasp_sync_s`` (classifier, ``grasp_mode:=topic``)
if windows end before their last packets.
"""
from __future__ import annotations

from typing import Any

from lsn_ros.nodes.classifier import ClassifierNode
from lsn_ros.nodes.common import STARTUP_ERRORS, StartupError, main_for, one_line
from lsn_ros.nodes.slip_detector import SlipDetectorNode

#: the nodes of the process, in start order
NODES = (ClassifierNode, SlipDetectorNode)


def build_nodes(**kwargs: Any) -> list[Any]:
    """Create the classifier and the slip detector (``kwargs`` go to both, e.g.
    ``context=``).

    Returns:
        ``[classifier, slip_detector]``, both serving.

    Raises:
        StartupError: one of them cannot start; the message starts with its name. The
            one already built is shut down and destroyed.
    """
    nodes: list[Any] = []
    for cls in NODES:
        try:
            nodes.append(cls(**kwargs))
        except STARTUP_ERRORS as exc:
            for node in nodes:
                node.destroy_node()   # stops its input thread and worker first
            raise StartupError(f'{cls.NODE_NAME}: {one_line(exc)}') from exc
    return nodes


def main(args: list[str] | None = None) -> int:
    return main_for(build_nodes, args)


if __name__ == '__main__':
    raise SystemExit(main())
