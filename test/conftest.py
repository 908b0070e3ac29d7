"""Shared fixtures: body models are built once per session (Anny loads from its cache)."""
from __future__ import annotations

import os

import pytest

# Every test that starts ROS nodes (the graph, `demo`) does so on a DDS domain of this
# session's own, on localhost only, so a second run or another ROS graph cannot cross-talk.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from vistracker_ros.body import create_body_model
from vistracker_ros.data.engine import Engine
from vistracker_ros.data.scene import sample_scene, split_pool


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    """A test, or a command it runs in this process (the benchmarks set one thread), leaves
    torch's thread count as it found it: the graph's replays compare nodes in this process
    with nodes in their own, and their floats agree only at the same count."""
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def anny_full():
    return create_body_model("anny", "full")


@pytest.fixture(scope="session")
def anny_fitting():
    return create_body_model("anny", "fitting")


@pytest.fixture(scope="session")
def anny_prefit():
    """The prefit's body model: the fitting mesh on the body-only rig."""
    return create_body_model("anny", "fitting_body")


@pytest.fixture(scope="session")
def short_sequence():
    """The 12-frame ground truth (30 fps) of a generated hold-and-turn with a basketball."""
    spec = sample_scene(3, "synth", "hold_and_turn", "basketball", split_pool("synth", 0))
    return Engine(render=False).ground_truth(spec, frames=12)


@pytest.fixture(scope="session")
def engine():
    """A data engine rendering at 320×240."""
    e = Engine(320, 240)
    yield e
    e.close()


@pytest.fixture(scope="session")
def small_spec():
    # Held from the first frame: 16 frames (half a second) are too short to walk up to an object.
    return sample_scene(5, "test", "hold_and_turn", "boxmedium", split_pool("test", 0))


@pytest.fixture(scope="session")
def generated(engine, small_spec, tmp_path_factory):
    """(folder, stats) of a 16-frame hold-and-turn sequence with a box at 320×240."""
    out = tmp_path_factory.mktemp("seq") / "boxmedium"
    stats = engine.generate(small_spec, out, frames=16)
    return out, stats


@pytest.fixture
def generated_split(generated, tmp_path):
    """A split folder holding a copy of the generated sequence alone (what the benchmarks and
    `train` read)."""
    import shutil

    folder, _ = generated
    split = tmp_path / "split"
    shutil.copytree(folder, split / folder.name)
    return split


def _with_keypoint_confidence(folder, dest, frames: int, confidence: float):
    import json
    import shutil

    from vistracker_ros.data.behave import BehaveSequence

    shutil.copytree(folder, dest)
    for name in BehaveSequence(dest).frames[:frames]:
        path = dest / name / "k1.color.json"
        doc = json.loads(path.read_text())
        doc["body_joints"][2::3] = [confidence] * len(doc["body_joints"][2::3])
        path.write_text(json.dumps(doc))
    return dest


@pytest.fixture
def with_keypoint_confidence():
    """``(folder, dest, frames, confidence) -> dest``: a copy of a sequence folder whose first
    ``frames`` frames have every keypoint's confidence set to ``confidence`` (a detector
    unsure of, or blind to, the person)."""
    return _with_keypoint_confidence


@pytest.fixture(scope="session")
def tiny_sifnet(generated, tmp_path_factory):
    """(weights, training arrays, loss before, loss after) of a SIF-Net trained 60 steps on the
    16-frame generated sequence."""
    import numpy as np
    import torch

    from vistracker_ros.sifnet.dataset import build_cache, load_cache
    from vistracker_ros.sifnet.model import SIFNet
    from vistracker_ros.sifnet.train import SifNetTrainConfig, _Batches, _Query, sifnet_loss, train_sifnet

    folder, _ = generated
    tmp = tmp_path_factory.mktemp("sifnet")
    # With the floor and the points on the object's rays (the default weights have neither).
    files = build_cache(folder.parent, tmp / "cache", every=2, points=1024, workers=1, ray_share=0.15)
    data = load_cache(files)
    cfg = SifNetTrainConfig(iterations=60, batch=4, points=256, validate_every=20, floor=True)
    batch = _Batches(data).sample(np.random.default_rng(5), 8, 512)

    def loss_of(net):
        with torch.no_grad():
            return sifnet_loss(_Query(net)(batch), batch, cfg)[0].item()

    torch.manual_seed(cfg.seed)
    before = loss_of(SIFNet(cfg.encoder, cfg.conditioning, cfg.width, context=cfg.context, floor=cfg.floor).eval())
    net = train_sifnet(data, None, tmp / "sifnet.pt", cfg, checkpoint=tmp / "sifnet.ckpt")
    return tmp / "sifnet.pt", data, before, loss_of(net)
