"""In-process ROS 2 test harness for the node tests (imported by test_*_node.py).

One private rclpy context, a MultiThreadedExecutor spun on a background thread, and a
``probe`` node for the test's own publishers, subscribers and clients. Every wait is
bounded; ``close`` (always run by the fixtures) stops the executor, destroys every node
and shuts the context down.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from assembler_ros.nodes.common import BackgroundSpinner


class Inbox:
    """Messages received on one subscription, in arrival order (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._messages: list[Any] = []

    def __call__(self, msg: Any) -> None:
        with self._lock:
            self._messages.append(msg)

    @property
    def messages(self) -> list[Any]:
        with self._lock:
            return list(self._messages)

    def wait_for(
        self, predicate: Callable[[Any], bool], timeout: float, what: str, start: int = 0
    ) -> Any:
        """The first message from index ``start`` on satisfying ``predicate``; AssertionError
        naming ``what`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            found = next((m for m in self.messages[start:] if predicate(m)), None)
            if found is not None:
                return found
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.01)


class RosHarness:
    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        self._nodes: list[Node] = []
        self.probe = self.add(Node("probe", context=self.context))
        self._spinner = BackgroundSpinner(self.executor, "ros_harness").start()

    def add(self, node: Node) -> Node:
        self._nodes.append(node)
        self.executor.add_node(node)
        return node

    def inbox(self, msg_type: type, topic: str, qos) -> Inbox:
        inbox = Inbox()
        self.probe.create_subscription(msg_type, topic, inbox, qos)
        return inbox

    def call_async(self, srv_type: type, name: str, request: Any, timeout: float = 5.0):
        client = self.probe.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"
        return client.call_async(request)

    def call(self, srv_type: type, name: str, request: Any, timeout: float) -> Any:
        return self.result(self.call_async(srv_type, name, request), timeout, name)

    @staticmethod
    def result(future, timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.005)
        return future.result()

    def close(self) -> None:
        self._spinner.stop()
        for node in self._nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)
