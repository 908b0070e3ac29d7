"""Every node's parameters are documented: in the README's table for the node and in its
section of config/vistracker.yaml (the ones every node shares, once each)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from vistracker_ros.config import load_config
from vistracker_ros.nodes.graph import node_parameters
from vistracker_ros.nodes.stages import NODES

README = (Path(__file__).resolve().parents[2] / "README.md").read_text()
SHARED = {"reliable_input", "input_depth", "output_depth", "diagnostics_period", "loss_grace", "silent_after",
          "threads"}
FROM_BODY = {"body_model", "body_model_path"}  # the configuration's body: section


@pytest.mark.parametrize("name", list(NODES))
def test_every_parameter_is_in_the_readme_and_the_configuration(name, ros_context, anny_prefit, anny_fitting):
    from rclpy.parameter import Parameter

    kwargs = {"prefit": {"model": anny_prefit}, "markers": {"model": anny_fitting}}.get(name, {})
    overrides = [Parameter(k, value=v) for k, v in node_parameters(name).items()]
    node = NODES[name].create(context=ros_context, parameter_overrides=overrides, **kwargs)
    try:
        declared = set(node._parameters) - {"use_sim_time", "start_type_description_service"}  # rclpy's own
    finally:
        node.destroy_node()
    section = README.split(f"**{name}**", 1)[1].split("\n**", 1)[0]
    documented = set(re.findall(r"`([a-z_]+)`", section))
    assert not declared - SHARED - documented, f"README lacks {name}'s {sorted(declared - SHARED - documented)}"
    for shared in SHARED:
        assert f"`{shared}`" in README
    config = set(load_config()[name]["ros__parameters"])
    assert not declared - SHARED - FROM_BODY - config, f"vistracker.yaml lacks {sorted(declared - SHARED - config)}"
    assert not config - declared, f"vistracker.yaml sets {sorted(config - declared)}, which {name} does not declare"


@pytest.mark.parametrize("name", ["prefit", "sifnet", "joint"])
def test_a_replay_holds_every_frame_in_flight_in_each_stage_queue(name):
    """A window's bodies reach SIF-Net at once: in a replay no stage's queue is shorter than the
    frames in flight (a 150-frame replay once lost 85 frames to SIF-Net's queue of 64)."""
    from vistracker_ros.nodes.stages import RunContext, declaration

    decl = declaration(name)
    params = node_parameters(name)
    assert decl.replay(params, RunContext("behave", "seq", max_in_flight=400))["max_queue"] == 400
    assert decl.replay({**params, "max_queue": 500}, RunContext("behave", "seq", max_in_flight=400))["max_queue"] == 500


def test_a_generated_sequence_tells_the_prefit_its_camera_height_and_pitch():
    from types import SimpleNamespace

    from vistracker_ros.nodes.stages import RunContext, declaration

    decl, params = declaration("prefit"), node_parameters("prefit")
    seq = SimpleNamespace(camera_height=1.1, camera_pitch=10.7)
    told = decl.replay(params, RunContext("behave", "seq", sequence=seq))
    assert told["camera_height"] == 1.1 and told["camera_pitch"] == 10.7
    # A BEHAVE recording without them, and a bag, leave the floor to the fit.
    assert "camera_height" not in decl.replay(params, RunContext("behave", "seq", sequence=SimpleNamespace(
        camera_height=None, camera_pitch=None)))
    assert "camera_height" not in decl.replay(params, RunContext("bag", "b.mcap", sequence=seq))
    # SIF-Net and the joint optimisation find that floor again under the bodies: the pitch alone.
    seq = SimpleNamespace(camera_height=1.1, camera_pitch=10.7, object_category=None, object_template=None)
    for name in ("sifnet", "joint"):
        told = declaration(name).replay(node_parameters(name), RunContext("behave", "seq", sequence=seq))
        assert told["camera_pitch"] == 10.7 and "camera_height" not in told, name


def test_a_runs_stage_parameters_come_without_importing_the_stages_modules():
    """`vistracker run` sets its stages' parameters before it starts them; for a live topic that
    takes neither torch's optimisation stack (roma, with torch._dynamo) nor a stage's module, and
    the frames each stage holds come from the configuration (prefit 64 + 2 × 16, joint 24 + 8)."""
    import subprocess
    import sys

    code = ("import sys; from vistracker_ros.nodes.graph import node_parameters; "
            "from vistracker_ros.nodes.stages import GRAPH, RunContext; "
            "ctx = RunContext('topic', '/cam/image_raw'); "
            "holds = {d.name: d.holds(node_parameters(d.name)) for d in GRAPH}; "
            "[d.live(node_parameters(d.name), ctx) for d in GRAPH]; "
            "print(holds['prefit'], holds['joint'], 'roma' in sys.modules, 'vistracker_ros.prefit' in sys.modules, "
            "'vistracker_ros.joint_optimisation' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["96", "32", "False", "False", "False"]
