"""Seeded scene variety: who, with what, in which room, seen by which camera.

Splits keep apart what a learned stage could memorise: each split draws its subjects
(Anny phenotypes), its object and clothing hues and its motion seeds from its own pool,
so no body shape, object colour or motion seed of the test split occurs in training.
"""
from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass

import numpy as np

from vistracker_ros.geometry import KINECT_K1, CameraIntrinsics
from vistracker_ros.data.motion import yaw_matrix
from vistracker_ros.data.render import ID_BACKGROUND, Mesh

__all__ = ["SPLITS", "SceneSpec", "look_at", "room_meshes", "sample_scene", "split_pool"]

SPLITS = ("train", "val", "test")
_HUE_BANDS = 24          # hue circle cut into bands dealt round-robin to the splits
_SUBJECTS = {"train": 24, "val": 4, "test": 6}
# Anny phenotypes (gender, age, muscle, weight, height, proportions): adults of 1.45–1.95 m.
# Age below ~0.45 gives children (0.05: a 0.8 m toddler), who do not carry tables.
_PHENOTYPE_LOW = (0.0, 0.45, 0.1, 0.1, 0.2, 0.2)
_PHENOTYPE_HIGH = (1.0, 1.0, 0.9, 0.9, 0.8, 0.8)
_SEED_BASE = {"train": 1_000_000, "val": 2_000_000, "test": 3_000_000, "synth": 0}


@dataclass
class SceneSpec:
    """Everything random about one sequence, drawn from its seed."""

    seed: int
    split: str
    program: str
    category: str
    shape: list            # Anny phenotype, 6 values in [0, 1]
    style: list            # gait, arm swing, lean, knee scales
    colors: dict           # name → RGB in [0, 1]: skin, shirt, pants, shoes, object
    light_dir: list        # in the world frame, towards the light
    ambient: float
    room_seed: int
    camera_distance: float
    camera_height: float
    camera_azimuth: float
    camera_behind: bool    # azimuth relative to the back of the person during the interaction
    target_height: float
    focal_scale: float

    def to_dict(self) -> dict:
        return asdict(self)


def split_pool(split: str, seed: int) -> dict:
    """The split's subjects (phenotypes) and hue bands, fixed by the benchmark seed."""
    k = SPLITS.index(split) if split in SPLITS else 0
    rng = np.random.default_rng([seed, 7919, k])
    n = _SUBJECTS.get(split, 8)
    subjects = rng.uniform(_PHENOTYPE_LOW, _PHENOTYPE_HIGH, (n, 6))
    bands = [b for b in range(_HUE_BANDS) if b % len(SPLITS) == k]
    return {"subjects": subjects, "bands": bands}


def _hue_color(rng, bands, sat=(0.35, 0.9), val=(0.3, 0.95)) -> list:
    band = rng.choice(bands)
    hue = (band + rng.uniform(0.05, 0.95)) / _HUE_BANDS
    return list(colorsys.hsv_to_rgb(hue, rng.uniform(*sat), rng.uniform(*val)))


def sample_scene(seed: int, split: str, program: str, category: str, pool: dict) -> SceneSpec:
    rng = np.random.default_rng([_SEED_BASE.get(split, 0), seed])
    subject = pool["subjects"][rng.integers(len(pool["subjects"]))]
    skin_tone = rng.uniform(0.25, 0.95)
    skin = list(colorsys.hsv_to_rgb(rng.uniform(0.03, 0.09), rng.uniform(0.3, 0.6), skin_tone))
    return SceneSpec(
        seed=int(seed), split=split, program=program, category=category,
        shape=[float(x) for x in np.clip(subject + rng.normal(0, 0.01, 6), 0, 1)],
        style=[float(x) for x in rng.uniform([0.7, 0.5, -1.0, 0.8], [1.2, 1.3, 1.5, 1.2])],
        colors={
            "skin": skin,
            "shirt": _hue_color(rng, pool["bands"]),
            "pants": _hue_color(rng, pool["bands"], val=(0.15, 0.7)),
            "shoes": list(np.full(3, rng.uniform(0.05, 0.4))),
            "object": _hue_color(rng, pool["bands"]),
        },
        light_dir=[float(x) for x in (rng.uniform(-1, 1), rng.uniform(0.6, 1.5), rng.uniform(-1, 1))],
        ambient=float(rng.uniform(0.25, 0.55)),
        room_seed=int(rng.integers(1 << 31)),
        camera_distance=float(rng.uniform(2.4, 3.8)),
        camera_height=float(rng.uniform(0.7, 1.8)),
        camera_azimuth=float(rng.uniform(-np.pi, np.pi)),
        camera_behind=bool(rng.random() < 0.6),
        target_height=float(rng.uniform(0.6, 1.0)),
        focal_scale=float(1.0 if rng.random() < 0.5 else rng.uniform(0.8, 1.25)),
    )


def intrinsics_for(spec: SceneSpec, width: int, height: int) -> CameraIntrinsics:
    """BEHAVE's Kinect k1 scaled to the image size, the focal length scaled by the scene."""
    k = KINECT_K1.scaled(width, height)
    return CameraIntrinsics(fx=k.fx * spec.focal_scale, fy=k.fy * spec.focal_scale, cx=k.cx, cy=k.cy,
                            width=width, height=height)


def look_at(eye, target) -> tuple[np.ndarray, np.ndarray]:
    """World (y up) → OpenCV camera (x right, y down, z forward): (R, t) with x_cam = R x_world + t."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0])   # right: forward × up (y down makes the frame right-handed)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return r, -r @ eye


def camera_pose(spec: SceneSpec, centre_xz: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera on a circle around the action; behind the person (±22°, below 1.4 m, so not
    looking over the shoulder) when ``camera_behind``, so that the body hides what it holds."""
    a = heading + np.pi + 0.12 * spec.camera_azimuth if spec.camera_behind else spec.camera_azimuth
    height = min(spec.camera_height, 1.4) if spec.camera_behind else spec.camera_height
    eye = np.array([centre_xz[0] + spec.camera_distance * np.sin(a), height,
                    centre_xz[1] + spec.camera_distance * np.cos(a)])
    return look_at(eye, [centre_xz[0], spec.target_height, centre_xz[1]])


def _quads(corners: np.ndarray, colors: np.ndarray):
    """Independent quads: (Q, 4, 3) corners and (Q, 3) colours → vertices, faces, colours."""
    q = len(corners)
    verts = corners.reshape(-1, 3)
    base = 4 * np.arange(q)[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    return verts, faces, np.repeat(colors, 4, axis=0)


def room_meshes(spec: SceneSpec, centre_xz, rotation: np.ndarray, translation: np.ndarray) -> list[Mesh]:
    """A tiled floor and three walls around the action, in the camera frame."""
    rng = np.random.default_rng(spec.room_seed)
    tile = rng.uniform(0.3, 0.8)
    n = int(np.ceil(20 / tile))
    base = np.array(colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.05, 0.5), rng.uniform(0.3, 0.8)))
    alt = np.clip(base * rng.uniform(0.6, 1.3), 0, 1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x0 = centre_xz[0] - 10 + i.reshape(-1) * tile
    z0 = centre_xz[1] - 10 + j.reshape(-1) * tile
    y = np.full_like(x0, -0.003)  # a hair below the soles and resting objects: no depth fighting
    corners = np.stack([np.stack([x0, y, z0], 1), np.stack([x0 + tile, y, z0], 1),
                        np.stack([x0 + tile, y, z0 + tile], 1), np.stack([x0, y, z0 + tile], 1)], 1)
    checker = ((i + j) % 2).reshape(-1, 1)
    colors = np.where(checker, base, alt) * rng.uniform(0.9, 1.1, (len(x0), 1))
    walls = []
    wall_base = np.array(colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.05, 0.4), rng.uniform(0.4, 0.95)))
    stripe = rng.uniform(0.2, 1.0)
    for k in range(4):
        yaw = yaw_matrix(k * np.pi / 2 + rng.uniform(-0.1, 0.1))
        dist = rng.uniform(7.0, 9.0)
        m = int(np.ceil(20 / stripe))
        u = -10 + np.arange(m) * stripe
        c = [np.stack([u, np.zeros(m), np.full(m, dist)], 1), np.stack([u + stripe, np.zeros(m), np.full(m, dist)], 1),
             np.stack([u + stripe, np.full(m, 3.0), np.full(m, dist)], 1), np.stack([u, np.full(m, 3.0), np.full(m, dist)], 1)]
        c = np.stack(c, 1) @ yaw.T + [centre_xz[0], 0, centre_xz[1]]
        walls.append((c, np.clip(wall_base * (1 + 0.15 * np.sin(np.arange(m) * rng.uniform(0.5, 3)))[:, None] * np.ones(3), 0, 1)))
    corners = np.concatenate([corners] + [w[0] for w in walls])
    colors = np.concatenate([colors] + [w[1] for w in walls])
    verts, faces, cols = _quads(corners, colors)
    return [Mesh(verts @ rotation.T + translation, faces, cols, ID_BACKGROUND)]
