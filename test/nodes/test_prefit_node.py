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


def test_the_person_mask_term_subscribes_the_masks_and_is_on_for_detected_sources(ros_context, anny_prefit):
    from vistracker_ros.nodes.stages import RunContext, declaration

    plain = PrefitNode(model=anny_prefit, context=ros_context)
    masked = PrefitNode(model=anny_prefit, context=ros_context, parameter_overrides=[Parameter("silhouette", value=1.0)])
    try:
        assert plain.cfg.w_silhouette == 0 and "frame/person_mask" not in plain.required_inputs
        assert masked.cfg.w_silhouette == 1.0
        assert {"frame/person_mask", "frame/object_mask"} <= set(masked.required_inputs)
    finally:
        plain.destroy_node()
        masked.destroy_node()
    prefit = declaration("prefit")
    assert prefit.replay({}, RunContext("video", "clip.mp4"))["silhouette"] == 1.0
    assert prefit.live({}, RunContext("camera", "/camera/image_raw"))["silhouette"] == 1.0
    upstream = prefit.replay({}, RunContext("behave", "seq")) | prefit.live({}, RunContext("topic", "x"))
    assert "silhouette" not in upstream and "lifter" not in upstream


def test_detected_sources_start_from_the_lifter_trained_on_the_detector(ros_context, anny_prefit):
    from vistracker_ros.nodes.stages import RunContext, declaration
    from vistracker_ros.prefit.lifter import LIFTER_MEDIAPIPE_PATH, load_lifter

    path = declaration("prefit").replay({}, RunContext("video", "clip.mp4"))["lifter"]
    assert path == str(LIFTER_MEDIAPIPE_PATH) and load_lifter(path).layout == "body25"
    node = PrefitNode(model=anny_prefit, context=ros_context, parameter_overrides=[Parameter("lifter", value=path)])
    try:
        assert node.lifter_path == path
    finally:
        node.destroy_node()
    with pytest.raises(FileNotFoundError, match="nowhere.pt"):
        PrefitNode(model=anny_prefit, context=ros_context, parameter_overrides=[Parameter("lifter", value="/nowhere.pt")])
