"""A subscription taken on a thread of its own, outside the executor.

rclpy's executor rebuilds its wait set over every entity of its nodes (subscriptions,
timers, the parameter services, QoS event handlers) in Python each time it wakes, and with
rmw_fastrtps a subscription's QoS event handlers wake a wait set on every message that
arrives (the wait returns with no event ready): at 1 000 packets/s the executor thread
spent ~40 % of its time rebuilding wait sets, more than decoding the packets.
:class:`SubscriptionPump` waits on a wait set of just the input subscription, its event
handlers and one guard condition, built in C, and takes every message waiting when it
wakes, so a message costs one ``take_message`` and its callback.

The subscription is created in an :class:`OwnThreadGroup`, which no executor waits on: its
QoS event handlers (incompatible QoS, incompatible type) run on the pump thread too.
"""
from __future__ import annotations

import atexit
from contextlib import ExitStack
import threading
import weakref
from typing import Any, Callable, TYPE_CHECKING

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

if TYPE_CHECKING:
    from rclpy.subscription import Subscription

__all__ = ['OwnThreadGroup', 'SubscriptionPump']

#: pumps whose thread may still run: stopped at interpreter exit, before Python ends its
#: daemon threads (one ended inside rcl's wait aborts the process: "terminate called")
_RUNNING: 'weakref.WeakSet[SubscriptionPump]' = weakref.WeakSet()


@atexit.register
def _stop_all() -> None:
    for pump in list(_RUNNING):
        pump.stop(timeout_s=1.0)


class OwnThreadGroup(CallbackGroup):
    """A callback group no executor waits on or runs: its subscription and the
    subscription's QoS event handlers are served by a :class:`SubscriptionPump`."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        """Nothing runs in this group on an executor."""


class SubscriptionPump:
    """Take the messages of one subscription on a thread of its own.

    Args:
        sub: the subscription (created with ``callback_group=OwnThreadGroup()``).
        context: its rclpy context.
        on_message: called as ``on_message(msg, info)`` for every message, in order, on
            the pump thread (``msg``: serialized bytes for a ``raw`` subscription; ``info``:
            the message info dict, as rclpy hands a two-argument callback).
        on_error: called with an exception ``on_message`` raised; the pump goes on.
        name: the thread's name.
        poll_s: the longest wait before the pump checks whether it is stopped.

    The thread runs from :meth:`start` until :meth:`stop`, or until the subscription or the
    context is destroyed (``InvalidHandle``) or shut down, or waiting or taking fails
    (reported to ``on_error``); :attr:`ended` then says why (empty while it runs or after
    :meth:`stop`).
    """

    def __init__(self, sub: 'Subscription', context: Any,
                 on_message: Callable[[Any, dict], None],
                 on_error: Callable[[BaseException], None], name: str,
                 poll_s: float = 0.1):
        self.sub = sub
        self.context = context
        self.on_message = on_message
        self.on_error = on_error
        self.poll_ns = int(poll_s * 1e9)
        self.taken = 0
        #: why the thread ended on its own ('' while running, or stopped by :meth:`stop`)
        self.ended = ''
        self._stop = threading.Event()
        self._events = list(getattr(sub, 'event_handlers', ()) or ())
        with context.handle:
            self._wake = _rclpy.GuardCondition(context.handle)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Start the pump thread."""
        _RUNNING.add(self)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (it finishes the message it is in) and wait for it."""
        self._stop.set()
        _RUNNING.discard(self)
        try:
            with self._wake:
                self._wake.trigger_guard_condition()
        except InvalidHandle:
            pass
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._wake.destroy_when_not_in_use()

    def _wait(self, wait_set: Any) -> bool:
        """Wait until a message may be there; False once the pump must end."""
        sub = self.sub
        with ExitStack() as held:   # none may be destroyed while waited on
            for h in (sub.handle, self._wake, self.context.handle, *self._events):
                held.enter_context(h)
            wait_set.clear_entities()
            wait_set.add_subscription(sub.handle)
            wait_set.add_guard_condition(self._wake)
            for ev in self._events:
                ev.add_to_wait_set(wait_set)
            wait_set.wait(self.poll_ns)
            for ev in self._events:
                if ev.is_ready(wait_set):
                    self._serve_event(ev)
        return not self._stop.is_set() and self.context.ok()

    def _serve_event(self, ev: Any) -> None:
        """Take a ready QoS event and run its callback (as the executor would)."""
        data = ev.take_data()
        if data:
            try:
                ev.callback(data)
            except Exception as exc:  # noqa: BLE001 - reported, the pump keeps serving
                self.on_error(exc)

    def _drain(self) -> None:
        """Take and hand on every message waiting now."""
        sub = self.sub
        while not self._stop.is_set():
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                return
            self.taken += 1
            try:
                self.on_message(*got)
            except Exception as exc:  # noqa: BLE001 - reported, the pump keeps serving
                self.on_error(exc)

    def _run(self) -> None:
        try:
            with self.context.handle:
                wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, len(self._events),
                                          self.context.handle)
            while self._wait(wait_set):
                self._drain()
            if not self._stop.is_set():
                self.ended = 'the context was shut down'
        except InvalidHandle:   # the subscription or the context is being destroyed
            if not self._stop.is_set():
                self.ended = 'the subscription or the context was destroyed'
        except Exception as exc:  # noqa: BLE001 - rcl refused a wait or take: reported
            self.ended = f'waiting or taking failed: {exc!r}'
            self.on_error(exc)
