"""How the in-process ROS tests serve a checkpoint: the predictor node and a peer, each test in a ROS domain
and a context of its own."""

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import rclpy
from rclpy.parameter import Parameter

from vidpred_ros.ros.runner import Spinner


@contextlib.contextmanager
def served(checkpoint: Path, parameters=(), domain: int = 40, peer_name: str = "test_peer") -> Iterator[tuple]:
    """The predictor node serving ``checkpoint`` and a peer node named ``peer_name``, both spinning."""
    os.environ["ROS_DOMAIN_ID"] = str(domain + os.getpid() % 50)
    context = rclpy.Context()
    rclpy.init(context=context)
    from vidpred_ros.ros.predictor_node import PredictorNode
    node = PredictorNode(context=context, parameter_overrides=[Parameter("model", value=str(checkpoint)),
                                                               *parameters])
    peer = rclpy.create_node(peer_name, context=context)
    spinners = [Spinner(n) for n in (node, node.service_node, peer)]
    try:
        yield node, peer
    finally:
        for spinner in spinners:
            spinner.stop()
        node.destroy_node()
        peer.destroy_node()
        rclpy.shutdown(context=context)
