"""Obstacles: the primitive and mesh obstacle type, the checks every obstacle passes before it is used, and its
MuJoCo geom. Below ``types`` (which re-exports ``Obstacle``): it imports nothing of camp_warp but ``errors`` and
``checks`` (and ``cover_cache``, within ``convex_parts``, which keeps its splits on disk)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from camp_warp import checks
from camp_warp.errors import InputError

OBSTACLE_TYPES = ("box", "sphere", "capsule", "cylinder", "plane", "mesh")


@checks.named_fields
@dataclass(frozen=True, eq=False)   # arrays: == is identity, as for Scene and Robot (compare fields to compare)
class Obstacle:
    """A static primitive obstacle.

    ``size`` by type: box (hx, hy, hz) half-extents; sphere (r, 0, 0); capsule (r, half_length, 0) along local z;
    cylinder (r, half_height, 0) along local z; plane (0, 0, 0), the half-space below local z = 0 is solid;
    mesh: ``vertices`` (V, 3) and ``faces`` (F, 3) in the local frame, convex (MuJoCo collides a mesh as its convex
    hull, so a non-convex mesh is rejected: ``convex_parts`` splits it into convex parts, one obstacle each).
    """

    type: str
    pos: np.ndarray      # (3,) world position
    quat: np.ndarray     # (4,) world orientation, MuJoCo order (w, x, y, z)
    size: np.ndarray     # (3,)
    name: str = ""
    rgba: tuple[float, float, float, float] = (0.95, 0.55, 0.65, 0.6)
    vertices: np.ndarray | None = None   # (V, 3) mesh vertices, local frame
    faces: np.ndarray | None = None      # (F, 3) mesh triangles


MAX_COORDINATE = 1e6   # [m] largest obstacle position, size or quaternion entry


def check_obstacle(o: Obstacle) -> np.ndarray | None:
    """Rejects an obstacle that cannot be collided with; returns a mesh obstacle's face planes (``mesh_planes``),
    which the check computes anyway, and None for a primitive."""
    if not isinstance(o.name, str):
        raise InputError(f"an obstacle's name must be a string; got {o.name!r}")
    if o.type not in OBSTACLE_TYPES:
        raise InputError(f"obstacle {o.name!r} has type {o.type!r}; supported: {OBSTACLE_TYPES}")
    for label, v, n in (("pos", o.pos, 3), ("quat", o.quat, 4), ("size", o.size, 3)):
        try:
            a = np.asarray(v, float)
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape != (n,) or not np.all(np.isfinite(a)):
            raise InputError(f"obstacle {o.name!r}: {label} must be {n} finite numbers, got {v!r}")
        if np.any(np.abs(a) > MAX_COORDINATE):
            raise InputError(f"obstacle {o.name!r}: {label} {v!r} holds a value beyond +-{MAX_COORDINATE:g} (metres "
                             f"for pos and size): the planner's float32 kernels and MuJoCo lose all precision there")
    if np.linalg.norm(o.quat) < 1e-9:
        raise InputError(f"obstacle {o.name!r}: quat is zero")
    try:
        rgba = np.asarray(o.rgba, float)
    except (TypeError, ValueError):
        rgba = None
    if rgba is None or rgba.shape != (4,) or not np.all((rgba >= 0) & (rgba <= 1)):
        raise InputError(f"obstacle {o.name!r}: rgba must be four numbers in [0, 1], got {o.rgba!r}")
    if o.type == "mesh":
        return mesh_planes(o)
    if o.type != "plane" and np.any(np.asarray(o.size)[:{"box": 3, "sphere": 1}.get(o.type, 2)] <= 0):
        raise InputError(f"obstacle {o.name!r}: a {o.type} needs positive sizes, got {o.size!r}")
    return None


def mesh_planes(o: Obstacle) -> np.ndarray:
    """Face planes (P, 4) as (n, d) with n . x <= d inside, of a convex mesh obstacle; rejects non-convex ones."""
    import trimesh

    v = np.asarray(o.vertices, float) if o.vertices is not None else None
    if v is None or v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.all(np.isfinite(v)):
        raise InputError(f"mesh obstacle {o.name!r} needs vertices (V >= 4, 3) of finite numbers")
    if np.any(np.abs(v) > MAX_COORDINATE):
        raise InputError(f"mesh obstacle {o.name!r}: a vertex lies beyond +-{MAX_COORDINATE:g} m")
    f = None if o.faces is None else np.asarray(o.faces)
    if f is not None and f.dtype.kind == "f" and np.all(np.isfinite(f)) and np.all(f == np.round(f)):
        f = f.astype(np.int64)   # whole numbers, as a text file read with np.loadtxt gives them
    if f is None or f.ndim != 2 or f.shape[1] != 3 or len(f) < 4 or f.dtype.kind not in "iu":
        raise InputError(f"mesh obstacle {o.name!r} needs faces (F >= 4, 3) of vertex indices (whole numbers); got "
                         f"{'none' if f is None else f'shape {f.shape}, dtype {f.dtype}'}")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(f"mesh obstacle {o.name!r}: faces index vertices {f.min()}..{f.max()}, but there are "
                         f"{len(v)} vertices (indices 0..{len(v) - 1})")
    centred = v - v.mean(axis=0)
    if np.linalg.matrix_rank(centred, tol=1e-9 * max(1.0, np.abs(centred).max())) < 3:
        raise InputError(f"mesh obstacle {o.name!r} is flat (its vertices span no volume); MuJoCo collides a mesh "
                         "as a solid: give it a thickness, or use a thin box")
    mesh = trimesh.Trimesh(vertices=v, faces=f.astype(np.int64), process=True)
    hull = mesh.convex_hull
    _, per_edge = np.unique(np.sort(mesh.edges, axis=1), axis=0, return_counts=True)
    if np.any(per_edge > 2) and np.all(per_edge % 2 == 0):   # closed, but solids meet along an edge
        raise NotConvex(
            f"mesh obstacle {o.name!r} is not convex: {int(np.sum(per_edge > 2))} edge(s) belong to more than "
            "two faces, as where two solids touch along an edge. MuJoCo collides meshes as their convex hulls, so "
            "pass one mesh obstacle per convex part (camp_warp.convex_parts(obstacle) splits it)")
    if not mesh.is_watertight:
        raise InputError(f"mesh obstacle {o.name!r} is not closed (some edges belong to one face only): MuJoCo "
                         "collides a mesh as a solid, so give it a closed surface (trimesh: mesh.fill_holes())")
    if not mesh.is_winding_consistent:
        raise InputError(f"mesh obstacle {o.name!r}: its faces are not wound consistently (some face the inside, "
                         "some the outside); orient them all outward (trimesh: mesh.fix_normals())")
    if mesh.volume < 0 and abs(-mesh.volume - hull.volume) <= 1e-3 * hull.volume:
        raise InputError(f"mesh obstacle {o.name!r}: its faces are wound inward (volume {mesh.volume:.4g} m^3); "
                         "reverse the order of each face's vertices (trimesh: mesh.invert())")
    if abs(mesh.volume - hull.volume) > 1e-3 * hull.volume:
        raise NotConvex(
            f"mesh obstacle {o.name!r} is not convex (volume {mesh.volume:.4g} vs its convex hull {hull.volume:.4g} "
            "m^3): MuJoCo collides meshes as their convex hulls, so split it into convex parts "
            "(camp_warp.convex_parts(obstacle); a scene file does it itself) and pass one mesh obstacle per part")
    n = hull.face_normals
    d = np.einsum("ij,ij->i", n, hull.vertices[hull.faces[:, 0]])
    planes = np.c_[n, d]
    # Merge coplanar triangles: one plane per face of the polytope.
    _, keep = np.unique(np.round(planes, 9), axis=0, return_index=True)
    return planes[np.sort(keep)]


class NotConvex(InputError):
    """A closed, consistently wound mesh obstacle that is not convex: what ``convex_parts`` splits."""


def convex_parts(o: Obstacle, threshold: float = 0.05, seed: int = 0) -> tuple[Obstacle, ...]:
    """The obstacle as convex obstacles: itself where it is convex (or not a mesh), else the parts of CoACD's
    approximate convex decomposition (Wei et al. 2022), each a convex mesh obstacle in the obstacle's frame, named
    ``name[k]``.

    Every part is the convex hull of a piece of the mesh, so together they hold the whole solid; ``threshold`` is
    CoACD's concavity bound (smaller: tighter parts, more of them), and ``seed`` makes the split reproducible. A
    split is kept in the cover cache (``cover_cache``: ``$XDG_CACHE_HOME/camp_warp/covers``), keyed by the mesh,
    the settings and CoACD's version. A mesh that is not closed, not consistently wound or flat is refused as
    ``check_obstacle`` refuses it.
    """
    if o.type != "mesh":
        return (o,)
    try:
        check_obstacle(o)
        return (o,)
    except NotConvex:
        pass
    threshold = checks.real("convex_parts: threshold", threshold, strict=True)
    if not threshold <= 1.0:
        raise InputError(f"convex_parts: threshold must be in (0, 1], CoACD's concavity bound; got {threshold!r}")
    from camp_warp import cover_cache

    seed = checks.seed(seed, "convex_parts: seed")
    vertices, faces = np.asarray(o.vertices, float), np.asarray(o.faces, np.int64)
    # Kept on disk beside the robots' covers (a split takes seconds), keyed by the mesh, the settings and CoACD's
    # version ("convex_parts 1": this function's format; a change of what it stores raises the number).
    entry = cover_cache.key("convex_parts 1", vertices, faces, threshold, seed, _coacd_version())
    hit = cover_cache.load("convex", entry)
    if hit is not None:
        counts = np.cumsum(np.r_[0, hit["nvert"]]), np.cumsum(np.r_[0, hit["nface"]])
        pieces = [(hit["vertices"][counts[0][i]: counts[0][i + 1]], hit["faces"][counts[1][i]: counts[1][i + 1]])
                  for i in range(len(hit["nvert"]))]
    else:
        import coacd

        coacd.set_log_level("error")
        pieces = [(np.asarray(v, float), np.asarray(f, np.int64))
                  for v, f in coacd.run_coacd(coacd.Mesh(vertices, faces), threshold=threshold, seed=seed)]
        cover_cache.store("convex", entry, {"vertices": np.concatenate([v for v, _ in pieces]).reshape(-1, 3),
                                        "faces": np.concatenate([f for _, f in pieces]).reshape(-1, 3),
                                        "nvert": np.array([len(v) for v, _ in pieces]),
                                        "nface": np.array([len(f) for _, f in pieces])})
    parts = tuple(Obstacle("mesh", o.pos, o.quat, np.zeros(3), f"{o.name}[{k}]", o.rgba, vertices=v, faces=f)
                  for k, (v, f) in enumerate(pieces))
    for part in parts:
        check_obstacle(part)
    return parts


def _coacd_version() -> str | None:
    from importlib import metadata

    try:
        return metadata.version("coacd")
    except metadata.PackageNotFoundError:
        return None


_OBSTACLE_GEOMS = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "plane": mujoco.mjtGeom.mjGEOM_PLANE,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
}


def spec_with_obstacles(mjcf: str, obstacles) -> mujoco.MjSpec:
    """The MJCF ``mjcf`` (a robot's) with every obstacle added as a static collidable geom of the world body; a
    mesh obstacle that ``check_obstacle`` refuses (a non-convex one, which MuJoCo would replace by its hull) is
    refused here too."""
    spec = mujoco.MjSpec.from_string(mjcf)
    # Obstacle geoms are named obstacle_<i>_<name> (obstacle_<i> without a name), so no two obstacles share one. A
    # robot geom or mesh may already hold that name (MuJoCo would refuse the scene for a repeated name): the
    # obstacle's then gets a suffix _1, _2, ... until it is unique; it keeps its obstacle_<i> prefix.
    geom_names = {g.name for g in spec.geoms}
    mesh_names = {m.name for m in spec.meshes}

    def unique(base: str, taken: set) -> str:
        name, k = base, 0
        while name in taken:
            k += 1
            name = f"{base}_{k}"
        taken.add(name)
        return name

    for i, o in enumerate(obstacles):
        g = spec.worldbody.add_geom()
        g.name = unique(f"obstacle_{i}_{o.name}" if o.name else f"obstacle_{i}", geom_names)
        g.type = _OBSTACLE_GEOMS[o.type]
        g.pos = np.asarray(o.pos, float)
        g.quat = np.asarray(o.quat, float)
        size = np.asarray(o.size, float).copy()
        if o.type == "plane":
            size = np.array([0.0, 0.0, 1.0])
        if o.type == "mesh":
            check_obstacle(o)
            mesh = spec.add_mesh()
            mesh.name = unique(f"{g.name}_mesh", mesh_names)
            mesh.uservert = np.asarray(o.vertices, float).ravel().tolist()
            mesh.userface = np.asarray(o.faces, int).ravel().tolist()
            g.meshname = mesh.name
        else:
            g.size = size
        g.rgba = list(o.rgba)
        g.contype = 1
        g.conaffinity = 1
    return spec
