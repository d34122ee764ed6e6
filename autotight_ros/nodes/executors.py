"""The rclpy executors a localizer can be spun by (``executor`` parameter, ``ros2 run`` default).

``events``: ``rclpy.experimental.EventsExecutor`` (rclpy >= Jazzy): the middleware's event
callbacks queue ready entities in C++, so a message is dispatched without rebuilding and
scanning a wait set of every subscription, timer, service and guard condition in Python per
``spin_once`` (what ``SingleThreadedExecutor`` does; ~0.1-0.3 ms per callback with the node's
~20 entities, docs/performance.md "Node"). ``single_threaded``: ``rclpy.executors.
SingleThreadedExecutor``, the classic one (bounded backlog). ``waitset`` (the default, see
``DEFAULT_EXECUTOR``): ``nodes.waitset_executor.WaitSetExecutor``, the
single-threaded model (messages taken from the KEEP_LAST queue, so the backlog stays bounded)
with its wait set built once and every ready entity served per wait, without rclpy's per-message
``Task``. All three run every callback of the node on one thread, so the node code needs no
locking under any.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

EXECUTORS = ("events", "single_threaded", "waitset")
#: waitset by default: under an input flood that the process cannot keep up with the
#: EventsExecutor queues every arriving message as an event in an unbounded C++ queue (measured:
#: 10 kHz for 30 s with tracemalloc, latency grew to seconds, p50 3.3 s), while the
#: single-threaded executors take from the DDS KEEP_LAST queue, whose depth bounds the backlog.
#: Of those two, waitset serves every ready entity per wait from a cached wait set, without
#: rclpy's per-message Task (docs/performance.md, "Node": a lower executor share of the round
#: trip and, under a 10x flood, answers at the solve rate where single_threaded falls behind).
DEFAULT_EXECUTOR = "waitset"


def events_executor_available() -> bool:
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError:
        return False
    return True


def make_executor(name: str, context: object | None = None):
    """A new executor of kind ``name`` (one of EXECUTORS) on ``context`` (default context when
    None); ValueError for another name, RuntimeError when ``events`` is not in this rclpy."""
    if name == "single_threaded":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    if name == "waitset":
        from .waitset_executor import WaitSetExecutor

        return WaitSetExecutor(context=context)
    if name == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError as err:
            raise RuntimeError(
                f"executor 'events' needs rclpy.experimental.EventsExecutor (rclpy >= Jazzy): {err}"
            ) from err
        return EventsExecutor(context=context)
    raise ValueError(f"unknown executor {name!r}; expected one of {list(EXECUTORS)}")


_MSG_AND_INFO = inspect.Signature(
    [
        inspect.Parameter("msg", inspect.Parameter.POSITIONAL_ONLY),
        inspect.Parameter("info", inspect.Parameter.POSITIONAL_ONLY),
    ]
)


def with_message_info(callback: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    """Subscription callback that receives ``(msg, message_info)`` under either executor.

    rclpy picks the "with message info" call from the callback's signature (two positional
    parameters). ``SingleThreadedExecutor`` then calls ``callback(msg, info)``; the Jazzy
    ``EventsExecutor`` (rclpy 7.1) calls it with the ``(msg, info)`` tuple as *one* argument
    (its C++ ``HandleSubscriptionReady`` does not unpack it), which a plain two-argument callback
    cannot take. The returned function declares the two-parameter signature (``__signature__``,
    what ``inspect.signature`` reports) and accepts both call forms.
    """

    def dispatch(*args: Any) -> Any:
        if len(args) == 1 and isinstance(args[0], tuple) and len(args[0]) == 2:
            return callback(*args[0])
        return callback(*args)

    dispatch.__signature__ = _MSG_AND_INFO  # type: ignore[attr-defined]
    dispatch.__wrapped_callback__ = callback  # type: ignore[attr-defined]
    return dispatch


def runs_tasks_after_queued_events(executor) -> bool:
    """True for the EventsExecutor: a task created in a callback runs after every event already
    in its queue (arrival order), so ``create_task`` means "after the messages that queued up
    meanwhile have been taken". (SingleThreadedExecutor runs a new task at its next
    ``spin_once``, before taking anything else.)"""
    return type(executor).__name__ == "EventsExecutor"
