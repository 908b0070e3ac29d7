"""The graph's stages, one declaration each: its node, its topics, what it holds and what a
replay or a live topic sets among its parameters.

``vistracker run`` builds the graph from ``GRAPH`` in data-flow order and names no stage
itself; a new stage (SIF-Net, the joint optimisation) joins by a declaration here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["DETECTED_SOURCES", "GRAPH", "NODES", "RunContext", "StageDecl", "declaration", "graph_for"]


@dataclass(frozen=True)
class RunContext:
    """What a stage's parameters may depend on in one run."""

    kind: str                # behave | bag | topic | video | camera
    where: str               # the folder, bag, video file or image topic
    sequence: Any = None     # the BehaveSequence of a behave: source
    rate: float = 0.0        # replay speed (0: as fast as the graph takes frames)
    max_in_flight: int = 0   # frames between the source and the outputs during a replay
    object: str = ""         # the object's category or mesh file (--object), where the source names none
    object_box: str = ""     # x,y,w,h (px) of the object in the first frame, for the detector (--object-box)
    fov_deg: float = 0.0     # the camera's horizontal field of view where it has no camera_info (--fov)


@dataclass(frozen=True)
class StageDecl:
    """One stage of the graph.

    ``holds(params)``: how many frames it may hold before its outputs come (a replay keeps
    more than all the stages' holds in flight). ``replay(params, ctx)`` / ``live(params, ctx)``:
    parameters the run sets on top of the configuration, unless the user set them.
    ``drops_frames``: its ``dropped`` count is of frames that never come out (so a replay
    stops waiting for them).
    """

    name: str
    node: str                                   # "module:Class"
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    holds: Callable[[dict], int] = lambda params: 0
    replay: Callable[[dict, RunContext], dict] = lambda params, ctx: {}
    live: Callable[[dict, RunContext], dict] = lambda params, ctx: {}
    drops_frames: bool = False
    in_graph: bool = True

    def create(self, **kwargs):
        import importlib

        module, cls = self.node.split(":")
        return getattr(importlib.import_module(module), cls)(**kwargs)


def _fov(params: dict, ctx: RunContext) -> dict:
    return {"fov_deg": float(ctx.fov_deg)} if ctx.fov_deg > 0 else {}


def _ingest_replay(params: dict, ctx: RunContext) -> dict:
    # When one input lags behind the others across processes, the synchroniser holds every frame in flight.
    return {"sync_queue": max(int(params.get("sync_queue", 10)), ctx.max_in_flight), **_fov(params, ctx)}


def _object_box(params: dict, ctx: RunContext) -> dict:
    if not ctx.object_box:
        return {}
    from vistracker_ros.detection import parse_box

    return {"object_box": list(parse_box(ctx.object_box))}


def _detector_replay(params: dict, ctx: RunContext) -> dict:
    # A replay loses no frame: the queue holds every frame in flight.
    return {"max_queue": max(int(params.get("max_queue", 4)), ctx.max_in_flight), **_object_box(params, ctx),
            **_object(params, ctx)}


def _param_or_default(params: dict, key: str, module: str, name: str) -> int:
    """params[key], else the constant ``name`` of ``module``, imported only then: the stages'
    modules import torch (seconds), and `vistracker run` reads this before it starts the nodes."""
    if key in params:
        return int(params[key])
    import importlib

    return int(getattr(importlib.import_module(module), name))


def _prefit_holds(params: dict) -> int:
    return (_param_or_default(params, "window", "vistracker_ros.prefit.windowed", "WINDOW")
            + 2 * _param_or_default(params, "stride", "vistracker_ros.prefit.windowed", "STRIDE"))


def _prefit_detected(params: dict, ctx: RunContext) -> dict:
    # The built-in detector's keypoints are noisier than an upstream OpenPose's: there the
    # person-mask term lowered the windowed CD w=10 on 5 of 6 test sequences (docs/prefit.md),
    # and the lifter trained on MediaPipe's own keypoints starts the fit (docs/detection.md).
    if ctx.kind not in DETECTED_SOURCES:
        return {}
    from vistracker_ros.prefit.lifter import LIFTER_MEDIAPIPE_PATH   # the prefit package: roma, torch._dynamo

    return {"silhouette": DETECTED_SILHOUETTE, "lifter": str(LIFTER_MEDIAPIPE_PATH)}


def _replay_queue(params: dict, ctx: RunContext, default: int) -> dict:
    # A replay loses no frame to a full stage queue: it holds every frame in flight.
    return {"max_queue": max(int(params.get("max_queue", default)), ctx.max_in_flight)}


def _prefit_replay(params: dict, ctx: RunContext) -> dict:
    # A replay's stages flush at the end of the stream, not on a pause; as fast as the graph
    # goes, the windows are bounded by their evaluations alone, so a replay gives the same
    # bodies on any machine.
    return {"flush_after": 1e9, **({"max_update_seconds": 0.0} if ctx.rate <= 0 else {}), **_prefit_detected(params, ctx),
            **_replay_queue(params, ctx, 256), **_known_floor(ctx)}


def _known_floor(ctx: RunContext) -> dict:
    # A generated sequence knows its camera's height and pitch as it knows its intrinsics
    # (info.json): they fix the body's monocular scale (docs/prefit.md).
    height = getattr(ctx.sequence, "camera_height", None) if ctx.kind == "behave" else None
    if height is None:
        return {}
    pitch = ctx.sequence.camera_pitch
    return {"camera_height": float(height), **({"camera_pitch": float(pitch)} if pitch is not None else {})}


def _known_pitch(ctx: RunContext) -> dict:
    # SIF-Net and the joint optimisation find the floor under the bodies again (sifnet/floor.py),
    # with the same pitch.
    return {k: v for k, v in _known_floor(ctx).items() if k == "camera_pitch"}


def _object(params: dict, ctx: RunContext) -> dict:
    """The object's template: the node's own parameter, else --object, else the sequence's."""
    seq = ctx.sequence
    if params.get("object"):
        return {}
    if ctx.object:
        return {"object": ctx.object}
    if seq is None or not seq.object_category:
        return {}
    return {"object": seq.object_template or seq.object_category}


def _joint_holds(params: dict) -> int:
    return (_param_or_default(params, "window", "vistracker_ros.joint_optimisation.run", "ONLINE_WINDOW")
            + _param_or_default(params, "stride", "vistracker_ros.joint_optimisation.run", "ONLINE_STRIDE"))


def _joint_replay(params: dict, ctx: RunContext) -> dict:
    # As the prefit's: flushed at the end of the stream, and as fast as the graph goes each update
    # is bounded by its evaluations alone, so a replay gives the same poses on any machine.
    return {**_object(params, ctx), "flush_after": 1e9,
            "sync_queue": max(int(params.get("sync_queue", 300)), ctx.max_in_flight),
            **({"max_update_seconds": 0.0} if ctx.rate <= 0 else {}), **_replay_queue(params, ctx, 256),
            **_known_pitch(ctx)}


DETECTOR = StageDecl(
    "detector", "vistracker_ros.nodes.detector_node:DetectorNode",
    inputs=("camera/image_raw", "camera/object_roi", "object/pose", "frame/camera_info"),
    outputs=("camera/person_mask", "camera/object_mask", "camera/keypoints"),
    replay=_detector_replay,
    live=lambda params, ctx: {"image": ctx.where, **_object_box(params, ctx), **_object(params, ctx)},
    in_graph=False)
INGEST = StageDecl(
    "ingest", "vistracker_ros.nodes.ingest_node:IngestNode",
    inputs=("camera/image_raw", "camera/camera_info", "camera/person_mask", "camera/object_mask", "camera/keypoints"),
    outputs=("frame/image", "frame/camera_info", "frame/person_mask", "frame/object_mask", "frame/keypoints"),
    replay=_ingest_replay, live=lambda params, ctx: {"image": ctx.where, **_fov(params, ctx)},
    drops_frames=True)
PREFIT = StageDecl(
    "prefit", "vistracker_ros.nodes.prefit_node:PrefitNode",
    # The masks only with the person-mask term (its ``silhouette`` weight > 0).
    inputs=("frame/keypoints", "frame/camera_info", "frame/person_mask", "frame/object_mask"),
    outputs=("body/joint_states_prefit", "body/pose_prefit"),
    holds=_prefit_holds, replay=_prefit_replay, live=_prefit_detected, drops_frames=True)
MARKERS = StageDecl(
    "markers", "vistracker_ros.nodes.markers_node:MarkersNode",
    inputs=("body/joint_states", "object/pose"), outputs=("markers", "contacts"), replay=_object, live=_object)
SIFNET = StageDecl(
    "sifnet", "vistracker_ros.nodes.sifnet_node:SifNetNode",
    inputs=("frame/image", "frame/camera_info", "frame/person_mask", "frame/object_mask", "body/joint_states_prefit"),
    outputs=("object/pose_raw", "object/visibility", "contacts_raw", "sifnet/points"),
    # A frame waits for its body: the prefit's hold, which a replay's in-flight count covers; the
    # bodies of a window come at once, and the network's queue takes them all.
    replay=lambda params, ctx: {**_object(params, ctx),
                                "max_waiting": max(int(params.get("max_waiting", 160)), ctx.max_in_flight),
                                **_replay_queue(params, ctx, 64), **_known_pitch(ctx)},
    live=_object)
HVOP = StageDecl(
    "hvop", "vistracker_ros.nodes.hvop_node:HvopNode",
    inputs=("body/joint_states_prefit", "object/pose_raw", "object/visibility"), outputs=("object/pose_hvop",),
    holds=lambda params: int(params.get("lag", 30)) + int(params.get("every", 10)),
    replay=lambda params, ctx: {**_object(params, ctx), "flush_after": 1e9,
                                "sync_queue": max(int(params.get("sync_queue", 300)), ctx.max_in_flight)},
    live=_object)
JOINT = StageDecl(
    "joint", "vistracker_ros.nodes.joint_node:JointNode",
    inputs=("body/joint_states_prefit", "object/visibility", "sifnet/points", "object/pose_hvop", "frame/person_mask",
            "frame/object_mask", "frame/camera_info"),
    outputs=("body/joint_states", "body/pose", "object/pose"), holds=_joint_holds, replay=_joint_replay, live=_object)

# Every node `vistracker node NAME` runs; those of the default graph, in data-flow order.
NODES: dict[str, StageDecl] = {d.name: d for d in (DETECTOR, INGEST, PREFIT, SIFNET, HVOP, JOINT, MARKERS)}
GRAPH: tuple[StageDecl, ...] = tuple(d for d in NODES.values() if d.in_graph)
# Sources that bring images alone: the detector makes their masks and keypoints, in front of ingest.
DETECTED_SOURCES = ("video", "camera")
# The prefit's person-mask weight on those sources.
DETECTED_SILHOUETTE = 1.0


def graph_for(kind: str) -> tuple[StageDecl, ...]:
    """The stages a source of this kind runs, in data-flow order."""
    return (DETECTOR, *GRAPH) if kind in DETECTED_SOURCES else GRAPH


def declaration(name: str) -> StageDecl:
    from vistracker_ros.nodes.graph import GraphError

    if name not in NODES:
        raise GraphError(f"unknown node {name!r}; nodes are {', '.join(NODES)}")
    return NODES[name]
