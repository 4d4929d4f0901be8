"""The process of every node: init, spin until SIGINT/SIGTERM, clean shutdown.

The pattern verified in the shared notes (ros2-from-wheels.md, "Clean shutdown"): rclpy's
own signal handlers off, ours set an event, a ``spin_once`` loop, then the node's own stop
work, ``destroy_node`` and ``try_shutdown`` -- 20/20 clean exits with code 0, where rclpy's
handlers race into ``ExternalShutdownException`` or a wait-set error.

Exit codes: 0 clean stop, 1 unexpected error, 2 the node could not start (bad parameters,
missing files: the message names the cause), or what ``on_stop`` returns.
"""
from __future__ import annotations

import signal
import sys
import threading
import traceback
from typing import Any, Callable, Optional, Sequence, Tuple, Type


def run_node(name: str, build: Callable[[], Any], args: Optional[Sequence[str]] = None, *,
             startup_errors: Tuple[Type[BaseException], ...] = (),
             period: float = 0.1,
             on_start: Optional[Callable[[Any], None]] = None,
             keep_running: Optional[Callable[[Any], bool]] = None,
             on_stop: Optional[Callable[[Any, Any], int]] = None,
             on_crash: Optional[Callable[[Any], None]] = None) -> int:
    """Run one node in this process.

    ``build()`` makes the node (after ``rclpy.init``); one of ``startup_errors`` raised there
    prints ``<name>: cannot start: <error>`` and exits 2. ``on_start(node)`` runs before the
    loop, ``keep_running(node)`` is checked every ``period`` s, ``on_stop(node, executor)``
    runs after a signal (or when ``keep_running`` is false) and returns the exit code,
    ``on_crash(node)`` runs after an unexpected exception (exit 1).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()

    def on_signal(signum, frame):  # noqa: ARG001
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=list(args) if args is not None else None,
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        try:
            node = build()
        except startup_errors as exc:
            print(f"{name}: cannot start: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if on_start is not None and not stop.is_set():
            on_start(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=period)
            if keep_running is not None and not keep_running(node):
                break
        if on_stop is not None:
            code = int(on_stop(node, executor) or 0)
    except Exception:  # noqa: BLE001 - report, exit 1, still shut down cleanly
        traceback.print_exc()
        code = 1
        if node is not None and on_crash is not None:
            try:
                on_crash(node)
            except Exception:  # noqa: BLE001
                traceback.print_exc()
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    return code
