"""`vistracker node NAME`: one node of the graph alone, so the graph can be spread over
processes and machines (DDS connects them). Parameters come from config/vistracker.yaml's
``NAME: ros__parameters:`` section; SIGINT or SIGTERM flushes what the node holds and stops it.
Anything after ``--ros-args`` goes to rclpy (remappings, ``-p name:=value``, which wins over
the configuration).
"""
from __future__ import annotations

import argparse
import json

from vistracker_ros.nodes.stages import NODES


def add_parser(sub) -> None:
    p = sub.add_parser("node", help="run one node of the graph", description=__doc__)
    p.add_argument("name", choices=list(NODES))
    p.add_argument("--namespace", default="")
    p.add_argument("--params-json", default="{}", help="parameter overrides as a JSON object")
    p.add_argument("--ros-args", nargs=argparse.REMAINDER, default=[], dest="ros_args")


def run(args: argparse.Namespace) -> int:
    from vistracker_ros.nodes.graph import run_node

    return run_node(args.name, args.namespace, json.loads(args.params_json), args.ros_args)
