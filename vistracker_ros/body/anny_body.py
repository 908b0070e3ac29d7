"""Anny (NAVER, Apache-2.0, MakeHuman CC0 assets) behind the BodyModel interface.

Three resolutions share one skeleton and one parameter vector: ``full`` (13 718 vertices)
for outputs and evaluation, ``fitting`` (the ``notoes_collapse10pc`` topology, 1 229
vertices) for fitting losses. Anny's keypoint regressor exists for the full topology only;
the fitting model takes its weights through a barycentric transfer onto its own surface.
``fitting_body``, the prefit's, is the fitting topology on a rig without the finger, toe
and eye bones (36 of 104 bones), whose rotations BodyParams never sets: their vertices go
to the hand and foot bones, which changes the rest frames of those two a little (hand and
toe vertices move by up to 1 cm, 0.4 mm on average, under random poses) and halves the
cost of a fitting step. The data engine's hand IK needs the finger bones and keeps ``fitting``.
"""
from __future__ import annotations

import functools
import os

import numpy as np
import roma
import torch
import trimesh

from vistracker_ros.body.layouts import BANK, MAIN_JOINTS
from vistracker_ros.body.model import BodyModel, BodyModelError, BodyOutput, BodyParams, ShapedBody, ShapedOutput
from vistracker_ros.body.parts import PART_NAMES, anny_bone_part
from vistracker_ros.geometry.rotations import second_difference

__all__ = ["AnnyBody", "AnnyShapedBody", "RIGS", "TOPOLOGIES"]

TOPOLOGIES = {"full": "anny", "fitting": "notoes_collapse10pc", "fitting_body": "notoes_collapse10pc"}
RIGS = {"full": "anny", "fitting": "anny", "fitting_body": "anny-nohands-notoes-noeyes"}

# MAIN_JOINTS → Anny bones. Anny's five spine bones run spine05 (lowest) to spine01.
_JOINT_BONES = {
    "left_hip": "upperleg01.L", "right_hip": "upperleg01.R", "spine1": "spine05",
    "left_knee": "lowerleg01.L", "right_knee": "lowerleg01.R", "spine2": "spine03",
    "left_ankle": "foot.L", "right_ankle": "foot.R", "spine3": "spine01", "neck": "neck01",
    "left_collar": "clavicle.L", "right_collar": "clavicle.R", "head": "head",
    "left_shoulder": "upperarm01.L", "right_shoulder": "upperarm01.R",
    "left_elbow": "lowerarm01.L", "right_elbow": "lowerarm01.R",
    "left_wrist": "wrist.L", "right_wrist": "wrist.R",
}

# Anny is z up, facing −y (Blender); the canonical body frame is y up, facing +z.
_ANNY_TO_CANONICAL = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@functools.lru_cache(maxsize=None)
def _anny(topology: str, rig: str = "anny"):
    import anny  # deferred: importing warp and anny costs seconds

    try:
        return anny.Anny(rig=rig, topology=topology, skinning_method="lbs").to(torch.float32)
    except Exception as exc:
        raise BodyModelError(
            f"cannot build the Anny '{topology}' topology with the '{rig}' rig "
            f"(cache: {os.environ.get('ANNY_CACHE_DIR', '~/.cache/anny')}): {exc}"
        ) from exc


def _nearest_vertex(vertices: np.ndarray, point: np.ndarray, mask: np.ndarray | None = None) -> int:
    d = np.linalg.norm(vertices - point, axis=1)
    if mask is not None:
        d = np.where(mask, d, np.inf)
    return int(np.argmin(d))


@functools.lru_cache(maxsize=None)
def _full_keypoint_bank() -> np.ndarray:
    """(K_bank, V_full) regression weights of the BANK keypoints on the full topology.

    The COCO-WholeBody body and foot points come from Anny's own regressor; MediaPipe's
    eye corners, mouth corners and hand points, which it lacks, are single vertices picked
    on the rest mesh next to anatomical landmarks.
    """
    import anny

    model = _anny(TOPOLOGIES["full"])
    coco = anny.KeypointsRegressor.coco(model)
    bank = np.zeros((len(BANK), len(model.template_vertices)), np.float32)
    for k, name in enumerate(BANK):
        if name in coco.labels:
            bank[k] = coco.regression_weights[coco.labels.index(name)].numpy()
    with torch.no_grad():
        rest = model()
    verts = rest["rest_vertices"][0].numpy()
    heads = rest["rest_bone_heads"][0].numpy()
    kp = {name: bank[k] @ verts for k, name in enumerate(BANK) if bank[k].any()}
    parts = _vertex_parts(model)
    head_mask = parts == PART_NAMES.index("head")
    picks = {
        # Anny frame: x to the body's left, z up, the face towards −y.
        "left_eye_inner": (kp["left_eye"] - [0.014, 0, 0], head_mask),
        "left_eye_outer": (kp["left_eye"] + [0.014, 0, 0], head_mask),
        "right_eye_inner": (kp["right_eye"] + [0.014, 0, 0], head_mask),
        "right_eye_outer": (kp["right_eye"] - [0.014, 0, 0], head_mask),
        "mouth_left": (kp["nose"] + [0.024, 0.0, -0.05], head_mask),
        "mouth_right": (kp["nose"] + [-0.024, 0.0, -0.05], head_mask),
    }
    bones = model.bone_labels
    for side, prefix in (("L", "left"), ("R", "right")):
        hand = parts == PART_NAMES.index(f"{prefix}_forearm")
        picks[f"{prefix}_pinky"] = (heads[bones.index(f"finger5-1.{side}")], hand)
        picks[f"{prefix}_index"] = (heads[bones.index(f"finger2-1.{side}")], hand)
        picks[f"{prefix}_thumb"] = (heads[bones.index(f"finger1-3.{side}")], hand)
    for name, (point, mask) in picks.items():
        bank[BANK.index(name), _nearest_vertex(verts, np.asarray(point), mask)] = 1.0
    return bank


def _vertex_parts(model) -> np.ndarray:
    """(V,) index into PART_NAMES of the bone that skins each vertex most."""
    weights = model.vertex_bone_weights.numpy()
    bones = model.vertex_bone_indices.numpy()
    dominant = bones[np.arange(len(bones)), np.argmax(weights, axis=1)]
    bone_part = np.array([PART_NAMES.index(anny_bone_part(b)) for b in model.bone_labels])
    return bone_part[dominant]


def _transfer_to(bank_full: np.ndarray, resolution: str) -> np.ndarray:
    """Move full-topology regression weights onto another resolution's topology by barycentric transfer.

    Each full vertex with a non-zero weight is replaced by its closest point on the other
    topology's rest surface, written in that triangle's barycentric coordinates.
    """
    full = _anny(TOPOLOGIES["full"])
    other = _anny(TOPOLOGIES[resolution], RIGS[resolution])
    with torch.no_grad():
        full_rest = full()["rest_vertices"][0].numpy()
        other_rest = other()["rest_vertices"][0].numpy()
    faces = other.get_triangular_faces().numpy()
    used = np.flatnonzero(np.abs(bank_full).sum(axis=0) > 0)
    surface = trimesh.Trimesh(other_rest, faces, process=False)
    closest, _, tri = trimesh.proximity.closest_point(surface, full_rest[used])
    bary = trimesh.triangles.points_to_barycentric(other_rest[faces[tri]], closest)
    out = np.zeros((bank_full.shape[0], len(other_rest)), np.float32)
    for j in range(3):
        np.add.at(out.T, faces[tri, j], (bary[:, j:j + 1] * bank_full[:, used].T).astype(np.float32))
    return out


def _one_shape(shape: torch.Tensor) -> torch.Tensor:
    """(B, S) shapes → (1, S) when every row is the same body, else unchanged.

    Anny broadcasts a single rest model over the batch, so one shape costs one blend of its
    shape targets instead of B (about half the forward pass of a sequence fit). Rows that
    are equal but optimised separately keep their own rows, so each gets its gradient.
    """
    if len(shape) < 2:
        return shape
    if shape.stride(0) == 0 or (not shape.requires_grad and torch.equal(shape, shape[:1].expand_as(shape))):
        return shape[:1]
    return shape


class AnnyBody(BodyModel):
    """Anny with the parameters of BodyParams.

    Args:
        resolution: ``"full"``, ``"fitting"`` or ``"fitting_body"`` (see TOPOLOGIES and RIGS).
    """

    name = "anny"

    def __init__(self, resolution: str = "full") -> None:
        super().__init__()
        if resolution not in TOPOLOGIES:
            raise BodyModelError(f"unknown Anny resolution {resolution!r}; known: {', '.join(TOPOLOGIES)}")
        self.resolution = resolution
        self.model = _anny(TOPOLOGIES[resolution], RIGS[resolution])
        self.phenotype_labels = tuple(self.model.phenotype_labels)
        self.shape_dim = len(self.phenotype_labels)
        bones = list(self.model.bone_labels)
        self.register_buffer("_joint_bones", torch.tensor([bones.index(_JOINT_BONES[j]) for j in MAIN_JOINTS]))
        self._root_bone = bones.index("root")
        self._num_bones = len(bones)
        bank = _full_keypoint_bank()
        if resolution != "full":
            bank = _transfer_to(bank, resolution)
        self.register_buffer("_bank", torch.from_numpy(bank))
        self._set_topology(self.model.get_triangular_faces(), torch.from_numpy(_vertex_parts(self.model)))

    @property
    def default_shape(self) -> torch.Tensor:
        return torch.full((self.shape_dim,), 0.5)

    def bone_poses(self, params: BodyParams) -> tuple[torch.Tensor, torch.Tensor]:
        """Vertices (B, V, 3) and bone poses (B, K, 4, 4), both in the output frame."""
        self.check_params(params)
        b = params.batch_size
        pose = torch.eye(4, dtype=params.transl.dtype).repeat(b, self._num_bones, 1, 1)
        root = roma.rotvec_to_rotmat(params.global_orient) @ _ANNY_TO_CANONICAL.to(params.transl)
        pose[:, self._root_bone, :3, :3] = root
        pose[:, self._root_bone, :3, 3] = params.transl
        pose[:, self._joint_bones, :3, :3] = roma.rotvec_to_rotmat(params.body_pose)
        out = self.model(pose_parameters=pose, phenotype_kwargs=_one_shape(params.shape))
        return out["vertices"], out["bone_poses"]

    def at_rest(self, shape: torch.Tensor) -> dict[str, torch.Tensor]:
        """Anny's output (its own dict, its z-up frame) for (B, S) shapes with every bone
        rotation the identity: ``bone_poses`` (B, K, 4, 4), ``rest_bone_poses``,
        ``rest_vertices`` (B, V, 3), …"""
        pose = torch.eye(4, dtype=shape.dtype).repeat(shape.shape[0], self._num_bones, 1, 1)
        return self.model(pose_parameters=pose, phenotype_kwargs=shape)

    def rest_bone_poses(self, shape: torch.Tensor) -> torch.Tensor:
        """(B, K, 4, 4) bone poses of Anny's own rest pose (its z-up frame) for (B, S) shapes."""
        return self.at_rest(shape)["bone_poses"]

    def rest_joint_frames(self) -> torch.Tensor:
        # Anny's bone frames at rest, in its z-up frame: the mirror there is the same
        # diag(−1, 1, 1), because the canonical frame keeps Anny's x axis.
        rest = self.rest_bone_poses(self.default_shape[None])[0, :, :3, :3]
        return rest[self._joint_bones]

    def shaped(self, shape: torch.Tensor) -> "AnnyShapedBody":
        return AnnyShapedBody(self, shape)

    @functools.cached_property
    def _posed_skeleton(self) -> _PosedSkeleton:
        return _PosedSkeleton(self)

    def forward(self, params: BodyParams) -> BodyOutput:
        vertices, bone_poses = self.bone_poses(params)
        heads = bone_poses[:, :, :3, 3]
        joints = torch.cat([heads[:, self._root_bone:self._root_bone + 1], heads[:, self._joint_bones]], dim=1)
        bank = torch.einsum("kv,bvd->bkd", self._bank, vertices)
        return BodyOutput(vertices=vertices, joints=joints, keypoint_bank=bank)


def _rigid_inverse(x: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) rigid transforms → their inverses."""
    return roma.Rigid.from_homogeneous(x).inverse().to_homogeneous()


class _PosedSkeleton:
    """The shape-free part of AnnyShapedBody: which bones BodyParams turns (slots: root,
    then MAIN_JOINTS), each one's nearest turned ancestor, and the tree's depth levels."""

    def __init__(self, body: "AnnyBody") -> None:
        model = body.model
        if model.pose_parameterization != "local-ref":
            raise BodyModelError(f"AnnyShapedBody needs Anny's 'local-ref' pose parameterization, "
                                 f"not {model.pose_parameterization!r}")
        if not torch.allclose(model.reference_bone_orientations[body._root_bone], torch.eye(3)):
            raise BodyModelError("AnnyShapedBody needs the root's reference orientation to be the identity")
        parents = model.kinematic_chain_indices[3].tolist()
        posed = [body._root_bone] + body._joint_bones.tolist()
        slot = {bone: i for i, bone in enumerate(posed)}

        def ancestor(bone: int) -> int:
            while bone not in slot:
                bone = parents[bone]
            return bone

        a = len(posed)
        self.bones = torch.tensor(posed)
        self.parent = torch.tensor([0] + [slot[ancestor(parents[b])] for b in posed[1:]])
        self.parent_bone = self.bones[self.parent]
        group = [slot[ancestor(b)] for b in range(body._num_bones)]
        self.group_bone = self.bones[torch.tensor(group)]                                      # (K,)
        self.assign = torch.nn.functional.one_hot(torch.tensor(group), a).to(torch.float32)  # (K, A)
        depth = [0] * a
        for i in range(1, a):
            depth[i] = depth[int(self.parent[i])] + 1
        self.levels = [torch.tensor([i for i in range(a) if depth[i] == d]) for d in range(1, max(depth) + 1)]
        order = torch.cat([torch.zeros(1, dtype=torch.long)] + self.levels).tolist()
        self.unorder = torch.argsort(torch.tensor(order))
        self.parent_position = [torch.tensor([order.index(int(self.parent[i])) for i in level])
                                for level in self.levels]
        weights = torch.zeros(len(model.vertex_bone_indices), body._num_bones)
        self.weights = weights.scatter_add_(1, model.vertex_bone_indices.long(), model.vertex_bone_weights.float())
        self.reference = model.reference_bone_orientations.float()


class AnnyShapedBody(ShapedBody):
    """Anny with one shape, as linear blend skinning over its posed bones alone (the root and
    the MAIN_JOINTS bones, A = 20), for fits.

    Anny's 'local-ref' chain poses bone c as W_c = W_p C_c [D_c | 0] [U_c | 0], with C_c
    fixed by the shape, D_c the bone's rotation and U_c its reference orientation. The bones
    BodyParams does not rotate (D_c = I) therefore move rigidly with their nearest posed
    ancestor a, and their skinning transforms W_c P_c⁻¹ are W_a · (W⁰_a)⁻¹ T⁰_c, where ⁰
    marks the values at identity rotations. So each vertex is Σ_a W_a u_va with u_va fixed
    by the shape, the posed bones chain as W_a = W_p L_a [D_a U_a | 0], and the mean squared
    vertex acceleration is a quadratic form (the Gram matrix of u) in the second differences
    of the W. Written here because Anny's forward recomputes the rest model and chains all
    its bones at every call: this is the same body to 1e-5 m at a quarter of the cost of a
    fitting step with a fixed shape. A shape that requires grad passes its gradient
    through the constants (one rest model per construction).
    """

    def __init__(self, body: AnnyBody, shape: torch.Tensor) -> None:
        super().__init__(body, shape)
        sk = body._posed_skeleton
        with torch.set_grad_enabled(shape.requires_grad):
            rest = body.at_rest(self.shape)
            w0 = rest["bone_poses"][0]                                                  # (K, 4, 4)
            t0 = w0 @ _rigid_inverse(rest["rest_bone_poses"][0])
            reference = roma.Rigid(sk.reference[sk.bones], torch.zeros(len(sk.bones), 3))
            link = _rigid_inverse(w0[sk.parent_bone]) @ w0[sk.bones] @ reference.inverse().to_homogeneous()
            carried = _rigid_inverse(w0[sk.group_bone]) @ t0                            # (K, 4, 4)
            vertices = rest["rest_vertices"][0]
            homogeneous = torch.cat([vertices, torch.ones(len(vertices), 1)], 1)
            per_bone = torch.einsum("vk,kij,vj->vki", sk.weights, carried, homogeneous)
            skin = torch.einsum("vki,ka->vai", per_bone, sk.assign)                     # (V, A, 4)
            flat = skin.reshape(len(skin), -1)
            self._link_rot, self._link_offset = link[:, :3, :3], link[:, :3, 3:]
            self._reference = sk.reference[sk.bones]
            self._skin = skin
            self._bank_skin = torch.einsum("kv,vaj->kaj", body._bank, skin)            # (K_bank, A, 4)
            self._gram = flat.T @ flat / len(skin)                                      # (4A, 4A)
        self._levels, self._parent_slot, self._unorder = sk.levels, sk.parent_position, sk.unorder

    def transforms(self, global_orient: torch.Tensor, body_pose: torch.Tensor, transl: torch.Tensor) -> torch.Tensor:
        """(B, A, 3, 4) world transforms W of the posed bones (root first, then MAIN_JOINTS)."""
        root = roma.rotvec_to_rotmat(global_orient) @ _ANNY_TO_CANONICAL.to(transl)
        local = self._link_rot[1:] @ roma.rotvec_to_rotmat(body_pose) @ self._reference[1:]
        local = torch.cat([root[:, None], local], 1)
        rot, pos = root[:, None], transl[:, None]
        for level, parent in zip(self._levels, self._parent_slot):  # one product per tree depth
            rp, tp = rot[:, parent], pos[:, parent]
            rot = torch.cat([rot, rp @ local[:, level]], 1)
            pos = torch.cat([pos, (rp @ self._link_offset[level])[..., 0] + tp], 1)
        return torch.cat([rot, pos[..., None]], -1)[:, self._unorder]

    def vertices(self, transforms: torch.Tensor) -> torch.Tensor:
        """(B, A, 3, 4) → (B, V, 3) metres."""
        return torch.einsum("baij,vaj->bvi", transforms, self._skin)

    def __call__(self, global_orient: torch.Tensor, body_pose: torch.Tensor, transl: torch.Tensor) -> ShapedOutput:
        w = self.transforms(global_orient, body_pose, transl)
        return ShapedOutput(torch.einsum("baij,kaj->bki", w, self._bank_skin), w.flatten(1))

    def points(self, out: ShapedOutput, index: torch.Tensor) -> torch.Tensor:
        w = out.motion.reshape(len(out.motion), -1, 3, 4)
        return torch.einsum("baij,vaj->bvi", w, self._skin[index])

    def acceleration(self, motion: torch.Tensor) -> torch.Tensor:
        a = second_difference(motion.reshape(len(motion), -1, 3, 4), 0)        # (T − 2, A, 3, 4)
        rows = a.transpose(1, 2).reshape(len(a), 3, -1)                         # (T − 2, 3, 4A)
        return torch.einsum("tri,ij,trj->t", rows, self._gram, rows)
