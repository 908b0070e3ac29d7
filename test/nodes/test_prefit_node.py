"""The prefit node's parameters reach the windowed fit."""
from __future__ import annotations

import pytest
from rclpy.parameter import Parameter

from vistracker_ros.nodes.prefit_node import PrefitNode
from vistracker_ros.nodes.stage import ParameterError
from vistracker_ros.prefit import PrefitConfig


def test_the_floor_parameter_turns_the_floor_term_off_for_a_moving_camera(ros_context, anny_prefit):
    for overrides, weight in (([], PrefitConfig.w_ground), ([Parameter("floor", value=False)], 0.0)):
        node = PrefitNode(model=anny_prefit, context=ros_context, parameter_overrides=overrides)
        try:
            assert node.cfg.w_ground == weight
        finally:
            node.destroy_node()
    with pytest.raises(ParameterError, match="parameter floor = 'no' is not a bool"):
        PrefitNode(model=anny_prefit, context=ros_context, parameter_overrides=[Parameter("floor", value="no")])
