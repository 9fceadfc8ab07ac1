"""One way to run a node of this package: spin until SIGINT or SIGTERM, then tear down in order.

rclpy's own signal handler shuts the context down at once, while callbacks may
still be publishing ("publisher's context is invalid") or an executor is
building its wait set; under ``ros2 launch``, which signals every node, that
race turned a clean stop into tracebacks and exit code 1. Here a signal only
sets an event: the spin loops end, then the nodes and the context go. Every
executor is single-threaded (docs/ros.md, "Threads"), so a callback runs only
inside its spin loop: once the loop has ended, none is running.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from vidpred_ros.errors import InputError


def spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool]) -> None:
    """Run callbacks until ``done()`` (checked every 0.1 s) or the context shuts down."""
    try:
        while not done():
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass


class Spinner:
    """A node spun by an executor of its own in a daemon thread, until ``stop`` (which waits for it)."""

    def __init__(self, node: Node):
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.done = threading.Event()
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def spin(self) -> None:
        spin_until(self.executor, self.done.is_set)
        self.done.set()

    def stop(self) -> None:
        self.done.set()
        self.thread.join()
        self.executor.shutdown()


def run_node(create: Callable[[], Node], name: str, work: Callable[[Node, threading.Event], None] | None = None,
             args: list[str] | None = None, main_thread_node: Callable[[Node], Node] | None = None,
             interrupt: Callable[[Node], None] | None = None) -> int:
    """Create the node and spin it in a thread of its own; ``work(node, stop)``, if given, runs in the main
    thread meanwhile.

    ``main_thread_node(node)``, if given, is a second node whose callbacks run in
    the main thread (the one that created both). ``interrupt(node)``, if given, runs
    when a signal comes, in the main thread, also in the middle of a long callback
    there (Python runs signal handlers between bytecodes), so that it can end that
    callback's work: ``ros2 launch`` escalates to SIGTERM after 5 s.
    Returns the exit code: 0 after a signal, 2 when the node refuses its parameters.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    node, spinner = None, None

    def on_signal(*_) -> None:
        stop.set()
        if interrupt is not None and node is not None:
            interrupt(node)

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, on_signal)
    try:
        node = create()
        spinner = Spinner(node)
        if main_thread_node is not None:
            main = SingleThreadedExecutor()
            main.add_node(main_thread_node(node))
            spin_until(main, lambda: stop.is_set() or spinner.done.is_set())
            main.shutdown()
        elif work is not None:
            work(node, stop)
        else:
            while not stop.is_set() and not spinner.done.is_set():
                stop.wait(0.1)
    except InputError as error:
        rclpy.logging.get_logger(name).fatal(str(error))
        return 2
    finally:
        stop.set()
        if spinner is not None:
            spinner.stop()
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
