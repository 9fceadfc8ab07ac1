"""One way to run a node of this package: spin until SIGINT or SIGTERM, then tear down in order.

rclpy's own signal handler shuts the context down at once, while callbacks may
still be publishing ("publisher's context is invalid") or an executor is
building its wait set; under ``ros2 launch``, which signals every node, that
race turned a clean stop into tracebacks and exit code 1. Here a signal only
sets an event: the spin loop ends, the executor waits for its callbacks, then
the node and the context go.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable

import rclpy
from rclpy.executors import (
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from vidpred_ros.errors import InputError


def drain(executor, timeout_s: float = 10.0) -> None:
    """Wait for the callbacks a MultiThreadedExecutor still runs, before the node they use is destroyed.

    Jazzy's ``Executor.shutdown`` does not wait for them (it tests its shutdown flag after setting it),
    so a sensor callback still running when the node went raised "cannot use Destroyable because
    destruction was requested", printed at exit as an exception that was never retrieved.
    """
    deadline = time.monotonic() + timeout_s
    for task in list(getattr(executor, "_futures", [])):
        while not task.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        if task.done():
            task.exception()  # fetched: a callback's own error is logged by the node, not at exit


class Spinner:
    """A node spun by an executor of its own in a daemon thread, until ``stop`` (which waits for callbacks)."""

    def __init__(self, node: Node, num_threads: int = 1):
        self.executor = (MultiThreadedExecutor(num_threads=num_threads, context=node.context) if num_threads > 1
                         else SingleThreadedExecutor(context=node.context))
        self.executor.add_node(node)
        self.done = threading.Event()
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def spin(self) -> None:
        try:
            while not self.done.is_set():
                self.executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            self.done.set()

    def stop(self) -> None:
        self.done.set()
        self.thread.join()
        drain(self.executor)
        self.executor.shutdown()


def run_node(create: Callable[[], Node], name: str, num_threads: int = 1,
             work: Callable[[Node, threading.Event], None] | None = None, args: list[str] | None = None,
             main_thread_node: Callable[[Node], Node] | None = None) -> int:
    """Create the node and spin it; ``work(node, stop)``, if given, runs in the main thread meanwhile.

    ``main_thread_node(node)``, if given, is a second node whose callbacks run in
    the main thread (the one that created both), while the node spins in a thread
    of its own; each has a single-threaded executor.
    Returns the exit code: 0 after a signal, 2 when the node refuses its parameters.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    node, spinners = None, []
    try:
        node = create()
        if main_thread_node is not None:
            spinners.append(Spinner(node))
            main = SingleThreadedExecutor()
            main.add_node(main_thread_node(node))
            try:
                while not stop.is_set() and not spinners[0].done.is_set():
                    main.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                pass
            finally:
                drain(main)
                main.shutdown()
        elif work is None:
            spinners.append(Spinner(node, num_threads))
            while not stop.is_set() and not spinners[0].done.is_set():
                stop.wait(0.1)
        else:
            spinners.append(Spinner(node, num_threads))
            work(node, stop)
    except InputError as error:
        rclpy.logging.get_logger(name).fatal(str(error))
        return 2
    finally:
        stop.set()
        for spinner in spinners:
            spinner.stop()
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
