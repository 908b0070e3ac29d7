"""The body-model interface every stage uses.

A body model maps parameters to a mesh in the camera frame (OpenCV optical axes, metres):

    v_cam = R(global_orient) · v_body(body_pose, shape) + transl

where ``v_body`` is the posed body in its canonical frame (y up, facing +z, left side at
+x, as SMPL) with the root joint (mid-hip) at the origin, so ``transl`` is the camera-frame
position of the root joint.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, fields

import numpy as np
import roma
import torch

from vistracker_ros.body.layouts import MAIN_JOINTS, layout_matrix, side_swap
from vistracker_ros.errors import VistrackerError
from vistracker_ros.geometry.rotations import second_difference

_SHAPED_CACHE = 4   # shapes posed_vertices keeps

__all__ = ["BodyModel", "BodyModelError", "BodyOutput", "BodyParams", "ShapedBody", "ShapedOutput", "scale_body"]


class BodyModelError(VistrackerError, ValueError):
    """A body model that cannot be built, or parameters it cannot take."""


@dataclass
class BodyParams:
    """Body parameters of a batch of B bodies (float32 tensors).

    Attributes:
        global_orient: (B, 3) axis-angle of the root in the camera frame, radians.
        body_pose: (B, J, 3) axis-angle of the MAIN_JOINTS in their parents' frames.
        transl: (B, 3) camera-frame root-joint position, metres.
        shape: (B, S) shape coefficients (Anny: 6 phenotypes in [0, 1]; SMPL: betas).
    """

    global_orient: torch.Tensor
    body_pose: torch.Tensor
    transl: torch.Tensor
    shape: torch.Tensor

    @property
    def batch_size(self) -> int:
        return int(self.transl.shape[0])

    def numpy(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name).detach().cpu().numpy() for f in fields(self)}

    @staticmethod
    def from_numpy(arrays: dict[str, np.ndarray]) -> "BodyParams":
        return BodyParams(**{f.name: torch.as_tensor(np.asarray(arrays[f.name]), dtype=torch.float32)
                             for f in fields(BodyParams)})


@dataclass
class BodyOutput:
    """Posed bodies in the camera frame.

    Attributes:
        vertices: (B, V, 3) metres.
        joints: (B, 1 + J, 3) root then MAIN_JOINTS positions, metres.
        keypoint_bank: (B, K_bank, 3) the BANK surface keypoints, metres.
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    keypoint_bank: torch.Tensor


class BodyModel(ABC, torch.nn.Module):
    """Interface of a body model (Anny, SMPL, …).

    Subclasses set ``name`` and ``shape_dim``, call ``_set_topology`` once, and implement
    ``default_shape`` and ``forward``.
    """

    name: str
    shape_dim: int
    joint_names: tuple[str, ...] = MAIN_JOINTS

    def __init__(self) -> None:
        super().__init__()
        self._layouts: dict[str, torch.Tensor] = {}
        self._shaped_cache: dict[bytes, ShapedBody] = {}   # posed_vertices' last shapes

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def _set_topology(self, faces: torch.Tensor, vertex_parts: torch.Tensor) -> None:
        self.register_buffer("_faces", faces.to(torch.int64))
        self.register_buffer("_parts", vertex_parts.to(torch.int64))

    @property
    def faces(self) -> torch.Tensor:
        """(F, 3) int64 triangle indices."""
        return self._faces

    @property
    def vertex_parts(self) -> torch.Tensor:
        """(V,) int64 index into PART_NAMES of each vertex's body part."""
        return self._parts

    @property
    @abstractmethod
    def default_shape(self) -> torch.Tensor:
        """(S,) the mean shape."""

    @abstractmethod
    def forward(self, params: BodyParams) -> BodyOutput:
        """Pose a batch of bodies."""

    def posed_vertices(self, body: dict[str, np.ndarray]) -> np.ndarray:
        """(V, 3) float32 vertices, metres, of one body (BodyParams arrays without the batch
        axis), without gradients. A stream's bodies keep their shape for many frames, so the
        shaped model (``shaped``) of the last few shapes is kept: Anny's own forward rebuilds
        its rest model at every call, four times the cost of posing a shaped one."""
        shape = np.asarray(body["shape"], np.float32).reshape(-1)
        key = shape.tobytes()
        cache = self._shaped_cache
        with torch.no_grad():
            if key not in cache:
                if len(cache) >= _SHAPED_CACHE:
                    cache.pop(next(iter(cache)))
                cache[key] = self.shaped(torch.from_numpy(shape))
            shaped = cache[key]
            out = shaped(*(torch.as_tensor(np.asarray(body[k], np.float32))[None]
                           for k in ("global_orient", "body_pose", "transl")))
            return shaped.points(out, torch.arange(len(self.vertex_parts)))[0].numpy()

    def shaped(self, shape: torch.Tensor) -> "ShapedBody":
        """The model with one shape (S,) held fixed, for fits that keep the shape; a model
        may override this with a faster equivalent (Anny does)."""
        return ShapedBody(self, shape)

    def keypoints(self, output: "BodyOutput | ShapedOutput", layout: str) -> torch.Tensor:
        """(B, K, 3) keypoints of a layout ('coco17', 'body25', 'mediapipe33'), metres."""
        if layout not in self._layouts:
            self._layouts[layout] = torch.from_numpy(layout_matrix(layout))
        weights = self._layouts[layout].to(output.keypoint_bank)
        return torch.einsum("kb,nbd->nkd", weights, output.keypoint_bank)

    def rest_joint_frames(self) -> torch.Tensor:
        """(J, 3, 3) each posed joint's frame at rest, in the body frame: a joint rotation of
        BodyParams acts in it. SMPL's joint frames are the body frame's."""
        return torch.eye(3).expand(self.num_joints, 3, 3)

    def mirror(self, params: BodyParams) -> BodyParams:
        """The bodies mirrored through the output frame's x = 0 plane, as seen in an image
        flipped left to right: left and right joints swap and each joint rotation R becomes
        A R Aᵀ, with A = Q_swapped⁻¹ · diag(−1, 1, 1) · Q (Q: rest joint frames), so the rest
        pose maps onto itself. Exact for a rest pose symmetric about x = 0 (Anny's is to a few mm: the
        mirrored joints land within 5 mm, the vertices within 6 mm)."""
        swap = torch.as_tensor(side_swap(self.joint_names))
        m = torch.diag(torch.tensor([-1.0, 1.0, 1.0])).to(params.transl)
        q = self.rest_joint_frames().to(params.transl)
        a = q[swap].transpose(-1, -2) @ m @ q
        pose = (a @ roma.rotvec_to_rotmat(params.body_pose) @ a.transpose(-1, -2))[:, swap]
        orient = m @ roma.rotvec_to_rotmat(params.global_orient) @ m
        return BodyParams(roma.rotmat_to_rotvec(orient), roma.rotmat_to_rotvec(pose), params.transl * m.diagonal(),
                          params.shape)

    def rest_params(self, batch_size: int = 1) -> BodyParams:
        """Mean shape, rest pose, identity orientation, at the origin."""
        return BodyParams(
            global_orient=torch.zeros(batch_size, 3),
            body_pose=torch.zeros(batch_size, self.num_joints, 3),
            transl=torch.zeros(batch_size, 3),
            shape=self.default_shape.expand(batch_size, -1).clone(),
        )

    def check_params(self, params: BodyParams) -> None:
        b = params.batch_size
        expected = {
            "global_orient": (b, 3),
            "body_pose": (b, self.num_joints, 3),
            "transl": (b, 3),
            "shape": (b, self.shape_dim),
        }
        for key, shape in expected.items():
            got = tuple(getattr(params, key).shape)
            if got != shape:
                raise BodyModelError(f"{self.name}: {key} has shape {got}, expected {shape}")


@dataclass
class ShapedOutput:
    """Posed bodies of one shape, as a fit reads them.

    Attributes:
        keypoint_bank: (B, K_bank, 3) the BANK surface keypoints, metres.
        motion: (B, D) what ``ShapedBody.acceleration`` takes the second difference of.
    """

    keypoint_bank: torch.Tensor
    motion: torch.Tensor


class ShapedBody:
    """A body model with one shape held fixed, as a fit that keeps the shape evaluates it.

    This generic form poses the whole model (the shape may require grad); ``BodyModel.shaped``
    may return a faster equivalent that gives the same keypoints and accelerations.

    Args:
        model: the body model.
        shape: (S,) or (1, S) shape coefficients.
    """

    def __init__(self, model: BodyModel, shape: torch.Tensor) -> None:
        self.model, self.shape = model, shape.reshape(1, -1)

    def __call__(self, global_orient: torch.Tensor, body_pose: torch.Tensor, transl: torch.Tensor) -> ShapedOutput:
        """(B, 3), (B, J, 3), (B, 3) as in BodyParams → B posed bodies."""
        out = self.model(BodyParams(global_orient, body_pose, transl, self.shape.expand(len(transl), -1)))
        return ShapedOutput(out.keypoint_bank, out.vertices.flatten(1))

    def points(self, out: ShapedOutput, index: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) the posed vertices ``index`` (N,) of ``out``, metres."""
        return out.motion.reshape(len(out.motion), -1, 3)[:, index]

    def acceleration(self, motion: torch.Tensor) -> torch.Tensor:
        """(T, D) motion of consecutive frames → (T − 2,) the squared vertex acceleration
        ‖H_i − 2H_{i+1} + H_{i+2}‖² averaged over the vertices, m² per frame²."""
        a = second_difference(motion.reshape(len(motion), -1, 3), 0)
        return (a ** 2).sum(-1).mean(-1)


def scale_body(model: "BodyModel", body: dict[str, np.ndarray], k: float, iterations: int = 60) -> dict[str, np.ndarray]:
    """T bodies (BodyParams arrays sharing one shape) k times larger and farther from the camera,
    which projects to the same image: the root translation times k, and the shape whose rest
    body best matches k times the given one (least squares over the vertices, root-centred)."""
    if abs(k - 1.0) < 1e-4:
        return {key: np.array(v) for key, v in body.items()}
    shape0 = torch.as_tensor(np.asarray(body["shape"][0]), dtype=torch.float32)[None]
    rest = model.rest_params(1)

    def vertices(shape):
        out = model(BodyParams(rest.global_orient, rest.body_pose, rest.transl, shape)).vertices[0]
        return out - out.mean(0)

    with torch.no_grad():
        target = k * vertices(shape0)
    logit = torch.logit(shape0.clamp(1e-3, 1 - 1e-3)).clone().requires_grad_(True)
    opt = torch.optim.LBFGS([logit], max_iter=iterations, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = (vertices(torch.sigmoid(logit)) - target).pow(2).sum(-1).mean()
        loss.backward()
        return loss

    opt.step(closure)
    out = {key: np.array(v) for key, v in body.items()}
    out["shape"] = np.repeat(torch.sigmoid(logit).detach().numpy(), len(body["transl"]), 0).astype(np.float32)
    out["transl"] = (np.asarray(body["transl"]) * k).astype(np.float32)
    return out
