"""``managed_classifier`` / ``managed_slip_detector``: the two nodes as managed
(lifecycle) nodes, ``rclpy.lifecycle``, for a bringup system that configures, activates,
deactivates and recovers them over the ``lifecycle_msgs`` services
(``~/change_state``, ``~/get_state``, ...).

Same names, topics, parameters, services and ``/diagnostics`` as the plain nodes; the
transitions run the plain node's construction steps
(:meth:`~lsn_ros.nodes.common.EventNode.bring_up`) one part at a time:

* **configure**: load and check the checkpoint (``load_model``), prepare the input path,
  create the outputs as lifecycle publishers and the ``~/reset`` service. A refused
  checkpoint returns FAILURE and leaves the node *unconfigured*; the reason is logged
  and shown in ``/diagnostics`` (WARN, ``configure_error``).
* **activate**: enable the publishers, subscribe to the input, start the worker.
* **deactivate**: unsubscribe the input, decide what was already queued, stop the
  worker, disable the publishers; the model stays loaded.
* **cleanup**: destroy what configure created and free the model.
* **shutdown**: from any state, then the process exits.

``/diagnostics`` is published in every state (key ``lifecycle_state``).

Spin them on a ``SingleThreadedExecutor`` (as the executables do): deactivate and cleanup
destroy entities, and with a ``MultiThreadedExecutor`` rclpy 7.1.6 can build its wait set
in another thread from a QoS event handler being destroyed and raise ``InvalidHandle``
there.
"""
from __future__ import annotations

import time
from typing import Any, TYPE_CHECKING

from rclpy.event_handler import PublisherEventCallbacks
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.lifecycle.publisher import LifecyclePublisher
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions

from lsn_ros.nodes.classifier import ClassifierNode
from lsn_ros.nodes.common import (EventNode, STARTUP_ERRORS, main_for, freeze_startup_heap,
                                  one_line, thaw_heap)
from lsn_ros.nodes.slip_detector import SlipDetectorNode

if TYPE_CHECKING:
    from lsn_ros.data.layout import SensorLayout

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class ManagedMixin(LifecycleNodeMixin):
    """Lifecycle transitions for an :class:`EventNode` subclass (put it first in the
    bases: ``class X(ManagedMixin, ClassifierNode)``). Construction declares the
    parameters and starts ``/diagnostics`` only; nothing is loaded until configure.

    Args:
        kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    """

    #: seconds deactivate waits for the queued packets to be decided
    DRAIN_S = 2.0

    def __init__(self, **kwargs: Any):
        EventNode.__init__(self, self.NODE_NAME, self.PARAMS, **kwargs)
        LifecycleNodeMixin.__init__(self)
        self.engine: Any = None
        self.configure_error = ''
        self._layout: SensorLayout | None = None
        self.start_diagnostics()
        self._baseline = self._entities()

    # ---- transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._layout = self.load_model()
            self.prepare_input(self._layout)
            self.create_outputs()
        except STARTUP_ERRORS as exc:
            self.configure_error = one_line(exc)
            self.get_logger().error(f'configure failed: {self.configure_error}')
            self._free()
            return FAILURE
        self.configure_error = ''
        self.get_logger().info(f'configured: {self.model_name} from {self.checkpoint_path}')
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_activate(state)   # enables the lifecycle publishers
        self.subscribe_input(self._layout)
        self.track_input()
        self._stop.clear()
        self.start_worker()
        self.announce()
        freeze_startup_heap()
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_input()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._free()
        self.get_logger().info('cleaned up: model freed')
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_input()
        self._free()
        if not self.done.done():
            self.done.set_result(True)
        return super().on_shutdown(state)

    # ---- helpers
    def _entities(self) -> set[Any]:
        return {*self.publishers, *self.subscriptions, *self.services, *self.timers}

    def _stop_input(self) -> None:
        """Unsubscribe the input, let the worker decide what is queued, stop it."""
        self.stop_input()
        sub = getattr(self, '_input_sub', None)
        if sub is not None:
            self.destroy_subscription(sub)
            self._input_sub = None
        deadline = time.monotonic() + self.DRAIN_S
        while len(self._queue) and time.monotonic() < deadline:
            time.sleep(0.01)
        self._stop.set()
        self._kick.set()
        if self._worker is not None:
            self._worker.join(timeout=2.0)
            self._worker = None

    def _free(self) -> None:
        """Destroy every entity created since construction and drop the model."""
        for entity in self._entities() - self._baseline:
            if isinstance(entity, LifecyclePublisher):
                self.destroy_lifecycle_publisher(entity)
            elif entity in set(self.publishers):
                self.destroy_publisher(entity)
            elif entity in set(self.subscriptions):
                self.destroy_subscription(entity)
            elif entity in set(self.services):
                self.destroy_service(entity)
            else:
                self.destroy_timer(entity)
        self.engine = None
        self._layout = None
        self.model_name, self.checkpoint_path = '?', ''
        thaw_heap()

    def make_publisher(self, msg_type: Any, topic: str, qos: QoSProfile) -> Any:
        """The outputs as lifecycle publishers (publish only while active)."""
        return self.create_lifecycle_publisher(
            msg_type, topic, qos,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
            event_callbacks=PublisherEventCallbacks(
                incompatible_qos=self._on_incompatible_qos))

    def lifecycle_state(self) -> str:
        """The current state's label (``unconfigured``, ``inactive``, ``active``...)."""
        return str(self._state_machine.current_state[1])

    # ---- what the plain node reports, in every state
    def health(self, counters: dict[str, int] | None = None
               ) -> tuple[int, str, dict[str, int]]:
        if self.lifecycle_state() == 'active':
            return super().health(counters)
        if self.configure_error:
            return 1, f'configure failed: {self.configure_error}', {}
        return 0, self.lifecycle_state(), {}

    def diagnostic_values(self) -> list[tuple[str, str]]:
        kv = [('lifecycle_state', self.lifecycle_state()),
              ('configure_error', self.configure_error)]
        return kv + (super().diagnostic_values() if self.engine is not None else [])

    def active_state(self) -> str:
        return super().active_state() if self.engine is not None else ''

    def apply_update(self, new: dict[str, Any]) -> None:
        if self.engine is not None:   # unconfigured: configure reads the new values
            super().apply_update(new)


class ManagedClassifierNode(ManagedMixin, ClassifierNode):
    """The classifier as a managed node (``managed_classifier``)."""


class ManagedSlipDetectorNode(ManagedMixin, SlipDetectorNode):
    """The slip detector as a managed node (``managed_slip_detector``)."""


def main_managed_classifier(args: list[str] | None = None) -> int:
    return main_for(ManagedClassifierNode, args)


def main_managed_slip_detector(args: list[str] | None = None) -> int:
    return main_for(ManagedSlipDetectorNode, args)
