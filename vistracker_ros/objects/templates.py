"""Object templates: the 20 BEHAVE categories built procedurally at real-world size.

Template frame: y up, x to the object's right, z to its front; metres. Every template is
centred at its vertex mean, so that an object pose reads v_cam = R @ v_template + t.

BEHAVE's scanned templates cannot be shipped here, so each category is assembled from
primitives (trimesh) and merged by a boolean union (manifold3d) into one closed surface
where the real object is closed, then resampled to a face budget that suits both the
Chamfer metric and vertex-based losses.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import manifold3d
import numpy as np
import trimesh

from vistracker_ros.errors import VistrackerError
from vistracker_ros.objects.symmetry import Symmetry

__all__ = [
    "CATEGORIES",
    "FACE_BUDGET",
    "ObjectTemplate",
    "ObjectTemplateError",
    "build_category",
    "load_template",
]

FACE_BUDGET = (1000, 2500)


class ObjectTemplateError(VistrackerError, ValueError):
    """An object template that cannot be built or read."""


@dataclass(frozen=True)
class ObjectTemplate:
    """A rigid object template.

    Attributes:
        name: category name or the mesh file's stem.
        vertices: (V, 3) float32, metres, centred at the vertex mean.
        faces: (F, 3) int64.
        symmetry: the rotations that leave the template unchanged, for evaluation.
        source: the category name, or the path the mesh was read from.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    symmetry: Symmetry
    source: str

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def posed(self, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
        """Vertices in the camera frame: (3, 3) rotation, (3,) translation → (V, 3)."""
        return self.vertices @ np.asarray(rotation, np.float32).T + np.asarray(translation, np.float32)

    def silhouette(self, rotation: np.ndarray, translation: np.ndarray, intrinsics) -> np.ndarray:
        """(H, W) bool: the pixels the posed template covers in the image of ``intrinsics``."""
        from vistracker_ros.geometry import silhouette

        return silhouette(self.posed(rotation, translation), self.faces, intrinsics)


# --- primitives --------------------------------------------------------------------------

def _box(size, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix(centre))


def _cylinder(radius, y0, y1, centre_xz=(0.0, 0.0), sections=32) -> trimesh.Trimesh:
    """A vertical cylinder from height y0 to y1."""
    m = trimesh.creation.cylinder(radius=radius, height=y1 - y0, sections=sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z axis → y axis
    m.apply_translation([centre_xz[0], (y0 + y1) / 2, centre_xz[1]])
    return m


def _bar(p0, p1, radius, sections=12) -> trimesh.Trimesh:
    """A cylinder between two points."""
    return trimesh.creation.cylinder(radius=radius, segment=[p0, p1], sections=sections)


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(parts, engine="manifold")


def _fit_face_budget(mesh: trimesh.Trimesh, budget=FACE_BUDGET) -> trimesh.Trimesh:
    """Split long edges until the face count lies inside the budget.

    Boxes and slabs come out of the union with a dozen faces each; vertex-based losses
    and contact labels need vertices spread over the surface. manifold3d's refinement
    keeps the surface closed (trimesh's edge splitting leaves T-junctions); the common
    edge length is found by bisection.
    """
    lo_faces, hi_faces = budget
    if lo_faces <= len(mesh.faces) <= hi_faces:
        return mesh
    if len(mesh.faces) > hi_faces:
        raise ObjectTemplateError(f"primitive assembly has {len(mesh.faces)} faces, over the budget {budget}")
    solid = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(mesh.vertices, np.float32),
            tri_verts=np.asarray(mesh.faces, np.uint32),
        )
    )
    lo, hi = 1e-3, float(mesh.scale)
    for _ in range(40):
        edge = np.sqrt(lo * hi)
        refined = solid.refine_to_length(edge).to_mesh()
        n_faces = len(refined.tri_verts)
        if n_faces > hi_faces:
            lo = edge
        elif n_faces < lo_faces:
            hi = edge
        else:
            return trimesh.Trimesh(refined.vert_properties[:, :3], refined.tri_verts)
    raise ObjectTemplateError(f"could not resample a mesh of {len(mesh.faces)} faces into {budget}")


# --- the categories ------------------------------------------------------------------------

def _backpack():
    body = _box((0.30, 0.42, 0.16), (0, 0.21, 0))
    pocket = _box((0.24, 0.18, 0.06), (0, 0.13, 0.10))
    straps = [_box((0.05, 0.36, 0.02), (x, 0.22, -0.085)) for x in (-0.08, 0.08)]
    handle = _bar((-0.04, 0.42, -0.02), (0.04, 0.42, -0.02), 0.012)
    handle_posts = [_bar((x, 0.40, -0.02), (x, 0.445, -0.02), 0.012) for x in (-0.04, 0.04)]
    return _union([body, pocket, *straps, handle, *handle_posts]), Symmetry.none()


def _ball(radius):
    def build():
        return trimesh.creation.icosphere(subdivisions=3, radius=radius), Symmetry.spherical()
    return build


def _box_category(size):
    def build():
        return _box(size, (0, size[1] / 2, 0)), Symmetry.box()
    return build


def _chairblack():
    """Office chair: seat, backrest, gas column and a five-star base."""
    parts = [
        _box((0.48, 0.08, 0.46), (0, 0.46, 0)),
        _box((0.44, 0.50, 0.06), (0, 0.80, -0.22)),
        _box((0.06, 0.16, 0.04), (0, 0.53, -0.20)),
        _cylinder(0.03, 0.06, 0.43, sections=16),
    ]
    for k in range(5):
        a = 2 * np.pi * k / 5 + 0.3  # off the axes: axis-aligned bars give slivers
        tip = (0.30 * np.sin(a), 0.06, 0.30 * np.cos(a))
        parts.append(_bar((0, 0.06, 0), tip, 0.02, sections=8))
        parts.append(_cylinder(0.025, 0.0, 0.05, centre_xz=(tip[0], tip[2]), sections=10))
    return _union(parts), Symmetry.none()


def _chairwood():
    """Wooden chair: four legs, seat, two back posts and two back slats."""
    parts = [_box((0.42, 0.04, 0.40), (0, 0.44, 0))]
    for x in (-0.18, 0.18):
        parts.append(_box((0.035, 0.42, 0.035), (x, 0.21, 0.17)))
        parts.append(_box((0.035, 0.90, 0.035), (x, 0.45, -0.18)))
    for y in (0.68, 0.84):
        parts.append(_box((0.36, 0.06, 0.02), (0, y, -0.18)))
    return _union(parts), Symmetry.none()


def _keyboard():
    base = _box((0.44, 0.022, 0.14), (0, 0.011, 0))
    keys = _box((0.40, 0.012, 0.105), (0, 0.026, 0.01))
    return _union([base, keys]), Symmetry.none()


def _monitor():
    screen = _box((0.56, 0.34, 0.04), (0, 0.30, 0))
    neck = _box((0.06, 0.16, 0.03), (0, 0.10, -0.04))
    base = _box((0.22, 0.015, 0.18), (0, 0.0075, -0.02))
    return _union([screen, neck, base]), Symmetry.none()


def _plasticcontainer():
    tub = _box((0.55, 0.30, 0.38), (0, 0.15, 0))
    lid = _box((0.57, 0.03, 0.40), (0, 0.305, 0))
    return _union([tub, lid]), Symmetry.cyclic(2, axis=(0, 1, 0))  # the lid breaks the flips


def _stool():
    parts = [_cylinder(0.17, 0.42, 0.46, sections=36)]
    for k in range(4):
        a = np.pi / 4 + k * np.pi / 2
        parts.append(_cylinder(0.016, 0.0, 0.43, centre_xz=(0.12 * np.cos(a), 0.12 * np.sin(a)), sections=10))
    return _union(parts), Symmetry.cyclic(4, axis=(0, 1, 0))


def _suitcase():
    parts = [_box((0.42, 0.62, 0.24), (0, 0.35, 0))]
    for x in (-0.10, 0.10):  # telescopic handle posts
        parts.append(_box((0.02, 0.14, 0.02), (x, 0.70, -0.08)))
    parts.append(_box((0.24, 0.03, 0.03), (0, 0.77, -0.08)))
    for x in (-0.17, 0.17):  # wheels at the back
        wheel = trimesh.creation.cylinder(radius=0.035, height=0.03, sections=16)
        wheel.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        wheel.apply_translation([x, 0.035, -0.09])
        parts.append(wheel)
    return _union(parts), Symmetry.none()


def _table(top_size, height, symmetry):
    def build():
        w, t, d = top_size
        parts = [_box(top_size, (0, height - t / 2, 0))]
        for x in (-w / 2 + 0.04, w / 2 - 0.04):
            for z in (-d / 2 + 0.04, d / 2 - 0.04):
                parts.append(_box((0.04, height - t, 0.04), (x, (height - t) / 2, z)))
        return _union(parts), symmetry
    return build


def _toolbox():
    parts = [_box((0.46, 0.20, 0.22), (0, 0.10, 0))]
    for x in (-0.15, 0.15):
        parts.append(_bar((x, 0.19, 0), (x, 0.27, 0), 0.012))
    parts.append(_bar((-0.16, 0.27, 0), (0.16, 0.27, 0), 0.015))
    return _union(parts), Symmetry.cyclic(2, axis=(0, 1, 0))


def _trashbin():
    outer = _cylinder(0.16, 0.0, 0.36, sections=40)
    inner = _cylinder(0.15, 0.012, 0.40, sections=40)
    return trimesh.boolean.difference([outer, inner], engine="manifold"), Symmetry.axial((0, 1, 0), flip=False)


def _yogamat():
    """A rolled mat: a solid roll lying along x."""
    roll = trimesh.creation.cylinder(radius=0.075, height=0.61, sections=40)
    roll.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return roll, Symmetry.axial((1, 0, 0), flip=True)


_BUILDERS: dict[str, Callable[[], tuple[trimesh.Trimesh, Symmetry]]] = {
    "backpack": _backpack,
    "basketball": _ball(0.12),
    "boxlarge": _box_category((0.55, 0.45, 0.40)),
    "boxlong": _box_category((0.85, 0.22, 0.18)),
    "boxmedium": _box_category((0.42, 0.33, 0.30)),
    "boxsmall": _box_category((0.30, 0.22, 0.20)),
    "boxtiny": _box_category((0.17, 0.12, 0.10)),
    "chairblack": _chairblack,
    "chairwood": _chairwood,
    "keyboard": _keyboard,
    "monitor": _monitor,
    "plasticcontainer": _plasticcontainer,
    "stool": _stool,
    "suitcase": _suitcase,
    "tablesmall": _table((0.60, 0.03, 0.40), 0.50, Symmetry.cyclic(2, axis=(0, 1, 0))),
    "tablesquare": _table((0.70, 0.03, 0.70), 0.72, Symmetry.cyclic(4, axis=(0, 1, 0))),
    "toolbox": _toolbox,
    "trashbin": _trashbin,
    "yogaball": _ball(0.33),
    "yogamat": _yogamat,
}

CATEGORIES: tuple[str, ...] = tuple(sorted(_BUILDERS))


def _centred(name: str, mesh: trimesh.Trimesh, symmetry: Symmetry, source: str) -> ObjectTemplate:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    vertices = vertices - vertices.mean(axis=0)
    return ObjectTemplate(
        name=name,
        vertices=vertices.astype(np.float32),
        faces=np.asarray(mesh.faces, dtype=np.int64),
        symmetry=symmetry,
        source=source,
    )


@functools.lru_cache(maxsize=None)
def build_category(name: str) -> ObjectTemplate:
    """The procedural template of one BEHAVE category (cached per process)."""
    if name not in _BUILDERS:
        raise ObjectTemplateError(f"unknown object category {name!r}; known: {', '.join(CATEGORIES)}")
    mesh, symmetry = _BUILDERS[name]()
    return _centred(name, _fit_face_budget(mesh), symmetry, source=name)


def load_template(spec: str | Path) -> ObjectTemplate:
    """A category name, or the path of any mesh file trimesh reads (no symmetry assumed)."""
    if isinstance(spec, str) and spec in _BUILDERS:
        return build_category(spec)
    path = Path(spec)
    if not path.is_file():
        raise ObjectTemplateError(f"{spec!s} is neither an object category ({', '.join(CATEGORIES)}) nor a mesh file")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for broken files
        raise ObjectTemplateError(f"cannot read mesh file {path}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ObjectTemplateError(f"mesh file {path} holds no triangles")
    return _centred(path.stem, mesh, Symmetry.none(), source=str(path))
