"""Loading a robot from MJCF: joint groups, limits, the capsule model and the self-collision pair list."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np

from camp_warp import budget
from camp_warp import capsules as cap
from camp_warp import checks, cover_cache
from camp_warp.assemble import read_model, recorded_joints, strip_visual_geoms  # noqa: F401 (re-exported)
from camp_warp.errors import AssumedLimitWarning, JointNameError, RobotModelError
from camp_warp.geometry import quat_to_mat, segment_segment
from camp_warp.types import Robot

_DEFAULT_XML = Path(__file__).resolve().parent.parent / "robots" / "ur5e_hand.xml"
_SUPPORTED_JOINTS = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}
_GEOM_NAMES = {
    mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
    mujoco.mjtGeom.mjGEOM_SPHERE: "sphere",
    mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder",
    mujoco.mjtGeom.mjGEOM_BOX: "box",
    mujoco.mjtGeom.mjGEOM_MESH: "mesh",
}
SELF_PAIR_SAMPLES = 512
DEFAULT_VELOCITY_LIMIT = np.pi


def default_robot_path() -> Path:
    """Path of the default robot's MJCF (installed as package data)."""
    try:
        from camp_warp.robots import default_robot

        return default_robot.XML_PATH
    except ImportError:  # running from a source tree without installing
        return _DEFAULT_XML


def _name_geoms(spec: mujoco.MjSpec) -> None:
    """Gives unnamed geoms the name ``geom<id>``, so that scenes and validation can refer to every geom."""
    for i, g in enumerate(spec.geoms):
        if not g.name:
            g.name = f"geom{i}"


def _portable_xml(spec: mujoco.MjSpec) -> str:
    """The spec's MJCF with its mesh and texture folders made absolute, so that the text compiles from any working
    directory (MuJoCo resolves relative asset paths against the model file's folder, or the working directory for a
    model without a file); the spec itself is left as it was."""
    base = Path(spec.modelfiledir or Path.cwd())
    saved = spec.meshdir, spec.texturedir
    try:
        for attr, value in zip(("meshdir", "texturedir"), saved):
            setattr(spec, attr, str((base / value).resolve()))
        return spec.to_xml()
    finally:
        spec.meshdir, spec.texturedir = saved


def _compile(path_or_spec) -> tuple[mujoco.MjModel, str, str]:
    """Compiles the input; returns the model, a description of the source, and MJCF text ('' if unknown)."""
    if isinstance(path_or_spec, mujoco.MjModel):
        return path_or_spec, "MjModel", ""
    if isinstance(path_or_spec, mujoco.MjSpec):
        _name_geoms(path_or_spec)
        try:
            model = path_or_spec.compile()
        except ValueError as e:  # MuJoCo's parser and compiler raise ValueError with their message
            raise RobotModelError(f"MuJoCo rejected the MjSpec: {e}") from e
        return model, f"MjSpec {path_or_spec.modelname!r}", _portable_xml(path_or_spec)
    if isinstance(path_or_spec, str) and path_or_spec.lstrip().startswith("<"):
        try:
            spec = mujoco.MjSpec.from_string(path_or_spec)
            _name_geoms(spec)
            return spec.compile(), "MJCF string", _portable_xml(spec)
        except ValueError as e:   # MuJoCo's parser and compiler
            raise RobotModelError(f"MuJoCo rejected the MJCF string: {e}") from e
    if isinstance(path_or_spec, (str, Path)):
        path = checks.path("the robot model file", path_or_spec)
        if not path.is_file():
            raise RobotModelError(f"robot model file not found: {str(path)!r}")
        try:
            spec = read_model(path)   # MJCF or URDF
            _name_geoms(spec)
            return spec.compile(), str(path), _portable_xml(spec)
        except ValueError as e:   # MuJoCo's parser and compiler
            raise RobotModelError(f"MuJoCo rejected the model {str(path)!r}: {e}") from e
    raise RobotModelError(
        f"cannot load a robot from {type(path_or_spec).__name__}; pass a path to an MJCF file, an mujoco.MjSpec "
        "or an mujoco.MjModel"
    )


def _joint_names(model: mujoco.MjModel) -> list[str]:
    return [model.joint(i).name for i in range(model.njnt)]


def _resolve_groups(model, arm_joints, hand_joints) -> tuple[list[str], list[str]]:
    names = _joint_names(model)
    movable = [n for i, n in enumerate(names) if int(model.jnt_type[i]) in _SUPPORTED_JOINTS]
    if arm_joints is None and hand_joints is None:
        raise JointNameError(
            f"say which joints are the arm and which the hand: pass arm_joints=[...] and hand_joints=[...]; "
            f"the model's hinge and slide joints are {movable}"
        )
    for label, g in (("arm_joints", arm_joints), ("hand_joints", hand_joints)):
        if isinstance(g, str):
            raise JointNameError(f"{label} takes a list of joint names; got the string {g!r} (write [{g!r}])")
        if isinstance(g, (set, frozenset)):
            raise JointNameError(f"{label} takes the joint names in q order (a list or tuple); got a "
                                 f"{type(g).__name__}, which has no order that holds between runs")
        if g is not None and (isinstance(g, (bytes, dict)) or not hasattr(g, "__iter__")):
            raise JointNameError(f"{label} takes a list of joint names in q order (or None); got "
                                 f"{type(g).__name__} {g!r}")
    arm = list(arm_joints) if arm_joints is not None else None
    hand = list(hand_joints) if hand_joints is not None else None
    given = [(label, n) for label, g in (("arm_joints", arm), ("hand_joints", hand)) if g is not None for n in g]
    for label, n in given:
        if not isinstance(n, str):
            raise JointNameError(f"{label}: joint names are strings; got {type(n).__name__} {n!r}")
        if n not in names:
            raise JointNameError(f"{label}: joint {n!r} does not exist in the model; its joints are {names}")
        jtype = model.jnt_type[names.index(n)]
        if int(jtype) not in _SUPPORTED_JOINTS:
            raise JointNameError(
                f"{label}: joint {n!r} is a {mujoco.mjtJoint(jtype).name} joint; arm and hand joints must be hinge "
                f"or slide joints, such as {movable}"
            )
    if arm is not None and hand is not None:
        both = sorted(set(arm) & set(hand))
        if both:
            raise JointNameError(f"joints {both} are in both the arm and the hand group; each joint goes in one")
    for label, g in (("arm_joints", arm), ("hand_joints", hand)):
        if g is not None and len(set(g)) != len(g):
            raise JointNameError(f"{label} names a joint twice: {g}")
    if arm is None:
        arm = [n for n in movable if n not in hand]
    if hand is None:
        hand = [n for n in movable if n not in arm]
    if not arm or not hand:
        raise JointNameError(f"both groups need at least one joint (arm {arm}, hand {hand}); joints: {movable}")
    return arm, hand


def _ancestors(model, b: int) -> list[int]:
    out = []
    while b != 0:
        out.append(b)
        b = int(model.body_parentid[b])
    return out


def _robot_bodies(model, joint_ids) -> np.ndarray:
    """Bodies of the subtree (below a child of the world) that holds every group joint."""
    roots = {_ancestors(model, int(model.jnt_bodyid[j]))[-1] for j in joint_ids}
    if len(roots) != 1:
        names = [model.body(r).name for r in roots]
        raise RobotModelError(f"the arm and hand joints lie in separate body trees {names}; they must form one robot")
    root = roots.pop()
    return np.array([b for b in range(1, model.nbody) if root in _ancestors(model, b)], int)


def _collides(model, g: int) -> bool:
    return bool(model.geom_contype[g] or model.geom_conaffinity[g])


def _check_links(model, bodies, body_dofs, hand_bodies, unchecked) -> tuple[str, ...]:
    """The moving links (bodies) that carry geoms of which none collides (contype = conaffinity = 0): neither the
    capsule model nor the exact check would see them, so a plan could pass them through an obstacle. An arm or a
    hand with no collision geom at all is refused; a link without one only where ``unchecked`` names it. Returns the
    names of the links accepted unchecked, in body order. A body with no geoms at all (a frame between two joints)
    has nothing to check. A link belongs to the hand where it or one of its ancestors is in ``hand_bodies``: a body
    welded to the palm (a cover, a camera mount) has no hand joint of its own, but it is part of the hand."""
    geoms: dict[int, list[int]] = {}
    for g in range(model.ngeom):
        geoms.setdefault(int(model.geom_bodyid[g]), []).append(g)
    moving = [int(b) for b in bodies if int(b) in geoms and body_dofs[b].any()]
    name = {b: model.body(b).name or f"body{b}" for b in moving}
    colliding = {b for b in moving if any(_collides(model, g) for g in geoms[b])}
    in_hand = {b for b in moving if any(a in hand_bodies for a in _ancestors(model, b))}   # _ancestors(b) holds b
    for label, group in (("arm", [b for b in moving if b not in in_hand]),
                         ("hand", [b for b in moving if b in in_hand])):
        if group and not colliding & set(group):
            raise RobotModelError(
                f"the {label} has no collision geometry: every geom of its links {[name[b] for b in group]} has "
                f"contype = conaffinity = 0, so neither the planner nor the exact check would see it. Give its "
                f"collision geoms a contype or conaffinity (MuJoCo's default is 1)")
    bare = [b for b in moving if b not in colliding]
    names = list(unchecked)
    for n in names:
        if n not in name.values():
            raise RobotModelError(f"unchecked_links: {n!r} is not a moving link of the robot with geoms; those are "
                                  f"{list(name.values())}")
        if n not in [name[b] for b in bare]:
            raise RobotModelError(f"unchecked_links: link {n!r} has collision geoms, so it is checked; name only "
                                  f"links without any ({[name[b] for b in bare] or 'this robot has none'})")
    refused = [b for b in bare if name[b] not in names]
    if refused:
        detail = "; ".join(f"{name[b]}: {[model.geom(g).name for g in geoms[b]][:4]}" for b in refused[:8])
        raise RobotModelError(
            f"links {[name[b] for b in refused]} carry geoms but none that collide (contype = conaffinity = 0; "
            f"{detail}): neither the planner nor the exact check would see them, so a plan could pass them through "
            f"an obstacle. Give them collision geoms, or accept them unchecked with "
            f"load_robot(..., unchecked_links={[name[b] for b in refused]}); every validation report then lists "
            f"them")
    return tuple(name[b] for b in bare)


def _body_capsules(model, robot_bodies):
    """Capsules of every collision geom on the robot's bodies, in the body frame."""
    bodies, geoms, p0s, p1s, radii, ratios = [], [], [], [], [], {}
    memo: dict = {}
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b not in robot_bodies or (model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0):
            continue
        gtype = int(model.geom_type[g])
        size = model.geom_size[g]
        name = model.geom(g).name or f"geom{g}"
        if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
            shapes = [cap.CapsuleShape(np.array([0, 0, -size[1]]), np.array([0, 0, size[1]]), float(size[0]))]
        elif gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
            shapes = [cap.CapsuleShape(np.zeros(3), np.zeros(3), float(size[0]))]
        elif gtype == mujoco.mjtGeom.mjGEOM_BOX:   # sizes equal to 1e-9 share the cover of the first
            half = size.copy()
            shapes, ratios[name] = cover_cache.cached_cover(memo, "box", np.round(half, 9),
                                                              lambda: cap.box_cover_and_ratio(half))
        elif gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
            rh = size[:2].copy()
            shapes, ratios[name] = cover_cache.cached_cover(memo, "cylinder", np.round(rh, 9),
                                                              lambda: cap.cylinder_cover_and_ratio(rh))
        elif gtype == mujoco.mjtGeom.mjGEOM_MESH:
            mid = int(model.geom_dataid[g])
            adr, num = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
            verts = np.array(model.mesh_vert[adr: adr + num], float)
            shapes, ratios[name] = cover_cache.cached_cover(memo, "mesh", verts,
                                                              lambda: cap.mesh_cover_and_ratio(verts))
        else:
            raise RobotModelError(
                f"robot geom {name!r} is a {mujoco.mjtGeom(gtype).name}; robot collision geoms must be one of "
                f"{sorted(_GEOM_NAMES.values())} (set contype=conaffinity=0 on purely visual geoms)"
            )
        rot = quat_to_mat(model.geom_quat[g])
        for s in shapes:
            bodies.append(b)
            geoms.append(g)
            p0s.append(model.geom_pos[g] + rot @ s.p0)
            p1s.append(model.geom_pos[g] + rot @ s.p1)
            radii.append(s.radius)
    if not bodies:
        raise RobotModelError("the robot has no collision geoms (geoms with contype or conaffinity set)")
    return (np.array(bodies), np.array(geoms), np.array(p0s), np.array(p1s), np.array(radii), ratios)


def _rigid_root(model, b: int) -> int:
    """The body that a chain of welded (jointless) bodies hangs from: bodies with the same root move together."""
    while b != 0 and model.body_jntnum[b] == 0:
        b = int(model.body_parentid[b])
    return b


def _excluded_bodies(model) -> set[tuple[int, int]]:
    out = set()
    for sig in model.exclude_signature[: model.nexclude]:
        b1, b2 = int(sig) >> 16, int(sig) & 0xFFFF      # MuJoCo packs (body1 << 16) + body2
        out.add((min(b1, b2), max(b1, b2)))
    return out


def world_capsules_mujoco(robot_like, model, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World capsule endpoints (B, ncap, 3) x2 for MuJoCo qpos rows (B, nq), through ``mj_kinematics``."""
    data = mujoco.MjData(model)
    body, p0, p1 = robot_like
    out0 = np.empty((len(qpos), len(body), 3))
    out1 = np.empty_like(out0)
    for i, qp in enumerate(qpos):
        data.qpos[:] = qp
        mujoco.mj_kinematics(model, data)
        xmat = data.xmat[body].reshape(-1, 3, 3)
        out0[i] = data.xpos[body] + np.einsum("cij,cj->ci", xmat, p0)
        out1[i] = data.xpos[body] + np.einsum("cij,cj->ci", xmat, p1)
    return out0, out1


_PAIR_CHUNK = 16   # samples a chunk of the self-pair distances


def _self_pairs(model, body, p0, p1, radius, qpos_adr, lower, upper, rng, excluded=frozenset()) -> np.ndarray:
    ncap = len(body)
    ii, jj = np.triu_indices(ncap, 1)
    keep = body[ii] != body[jj]
    roots = np.array([_rigid_root(model, int(b)) for b in range(model.nbody)])
    parent_root = np.array([_rigid_root(model, int(model.body_parentid[r])) if r else 0 for r in roots])
    ri, rj = roots[body[ii]], roots[body[jj]]
    same_or_adjacent = (ri == rj) | (parent_root[ri] == rj) | (parent_root[rj] == ri)
    keep &= ~same_or_adjacent
    excl = _excluded_bodies(model) | set(excluded)
    keep &= np.array([(min(a, b), max(a, b)) not in excl for a, b in zip(body[ii], body[jj])], bool)
    ii, jj = ii[keep], jj[keep]
    budget.check_self_pairs(ncap, len(ii), SELF_PAIR_SAMPLES, at_once=_PAIR_CHUNK)
    # Pairs that touch in every sampled configuration touch by construction: checking them forbids everything.
    qpos = np.tile(model.qpos0, (SELF_PAIR_SAMPLES, 1))
    lo, hi = np.maximum(lower, -np.pi), np.minimum(upper, np.pi)
    qpos[:, qpos_adr] = rng.uniform(lo, hi, (SELF_PAIR_SAMPLES, len(qpos_adr)))
    w0, w1 = world_capsules_mujoco((body, p0, p1), model, qpos)
    # In chunks of samples, so that a robot of 255 capsules and 21,000 pairs needs tens of MB, not 4 GB; each
    # distance is the same computation as all at once. A pair apart in one sample is kept whatever the others say,
    # so each chunk measures only the pairs that touched in every sample before it.
    touching = np.arange(len(ii))
    for k in range(0, SELF_PAIR_SAMPLES, _PAIR_CHUNK):
        i, j = ii[touching], jj[touching]
        _, _, dist = segment_segment(w0[k: k + _PAIR_CHUNK, i], w1[k: k + _PAIR_CHUNK, i],
                                     w0[k: k + _PAIR_CHUNK, j], w1[k: k + _PAIR_CHUNK, j])
        touching = touching[np.all(dist - radius[i] - radius[j] <= 0.0, axis=0)]
    apart = ~np.isin(np.arange(len(ii)), touching)
    return np.stack([ii[apart], jj[apart]], axis=1).astype(np.int32)


def _named_excludes(model, pairs) -> frozenset[tuple[int, int]]:
    """Body-id pairs (low, high) of ``load_robot(exclude_pairs=...)``, each name checked."""
    if isinstance(pairs, (str, bytes, dict)) or not hasattr(pairs, "__iter__"):
        raise RobotModelError(f"exclude_pairs takes a list of (link, link) name pairs; got {pairs!r}")
    names = [model.body(b).name for b in range(model.nbody)]
    out = set()
    for pair in pairs:
        if isinstance(pair, (str, bytes)) or len(pair) != 2 or not all(isinstance(n, str) for n in pair):
            raise RobotModelError(f"exclude_pairs takes (link, link) name pairs; got {pair!r}")
        ids = []
        for n in pair:
            if n not in names:
                import difflib

                close = difflib.get_close_matches(n, names, 1)
                raise RobotModelError(f"exclude_pairs: the model has no link (body) {n!r}"
                                      + (f"; did you mean {close[0]!r}?" if close else ""))
            ids.append(names.index(n))
        if ids[0] == ids[1]:
            raise RobotModelError(f"exclude_pairs: {pair!r} names one link twice")
        out.add((min(ids), max(ids)))
    return frozenset(out)


def _cached_self_pairs(model, body, p0, p1, radius, qpos_adr, lower, upper, seed: int,
                       excluded=frozenset()) -> np.ndarray:
    """``_self_pairs`` through the cover cache: keyed by everything it reads (the kinematic tree and its joints,
    the capsules, the ranges sampled, the contact excludes and the seed)."""
    k = cover_cache.key("self_pairs", SELF_PAIR_SAMPLES, seed, model.nq, model.qpos0, model.body_parentid,
                        model.body_pos, model.body_quat, model.body_jntadr, model.body_jntnum, model.jnt_type,
                        model.jnt_pos, model.jnt_axis, model.jnt_qposadr, model.jnt_bodyid,
                        model.exclude_signature[: model.nexclude], sorted(excluded), body, p0, p1, radius, qpos_adr,
                        lower, upper)
    hit = cover_cache.load("pairs", k)
    if hit is not None:
        return hit["pairs"].astype(np.int32)
    pairs = _self_pairs(model, body, p0, p1, radius, qpos_adr, lower, upper, np.random.default_rng(seed), excluded)
    cover_cache.store("pairs", k, {"pairs": pairs})
    return pairs


def _sites(model, robot_bodies, hand_bodies, capsule_body, capsule_p0, capsule_p1, capsule_radius):
    sites = {}
    for s in range(model.nsite):
        b = int(model.site_bodyid[s])
        if b in robot_bodies:
            sites[model.site(s).name or f"site{s}"] = (b, np.array(model.site_pos[s], float))
    tips = tuple(n for n in sites if n.endswith("tip") and sites[n][0] in hand_bodies)
    if not tips:
        # No tip sites: a site at the far end of each leaf body's collision capsules.
        children = {int(model.body_parentid[b]) for b in range(1, model.nbody)}
        leaves = [b for b in hand_bodies if b not in children and np.any(capsule_body == b)]
        names = []
        for b in leaves:
            k = np.flatnonzero(capsule_body == b)
            ends = np.vstack([capsule_p0[k], capsule_p1[k]])
            far = ends[np.argmax(np.linalg.norm(ends, axis=1))]
            direction = far / max(np.linalg.norm(far), 1e-9)
            name = f"{model.body(b).name or 'body%d' % b}_tip"
            sites[name] = (b, far + direction * float(capsule_radius[k].max()))
            names.append(name)
        tips = tuple(names)
    palms = [n for n in sites if "palm" in n and sites[n][0] in hand_bodies]
    if palms:
        palm = palms[0]
    else:
        hand_root = min(hand_bodies)
        palm = "palm"
        sites[palm] = (hand_root, np.zeros(3))
    return sites, tips, palm


def _numeric_mismatch(nvalues: int, names: list[str], numeric: str = "camp_velocity_limit",
                      option: str = "velocity_limit") -> str:
    """Why a per-joint numeric (camp_velocity_limit, camp_acceleration_limit) does not fit the model: it has one
    value per joint, so a joint was added or removed without its value. Where the model is the default robot's with
    joints removed or added, they are named."""
    from camp_warp.robots.default_robot import ARM_JOINTS, hand_joint_names

    default = list(ARM_JOINTS) + list(hand_joint_names())
    missing = [n for n in default if n not in names]
    extra = [n for n in names if n not in default]
    diff = ""
    if nvalues == len(default) and (missing or extra) and len(missing) + len(extra) < len(default):
        diff = (f": the model lacks the default robot's joints {missing}" if missing else ":") + \
            (f"{' and' if missing else ''} adds the joints {extra}" if extra else "")
    return (f"the model's {numeric} numeric has {nvalues} values, one per joint in the model's joint order, "
            f"but the model has {len(names)} joints{diff}. Remove (or add) the values of the joints removed (or "
            f"added), or pass {option}= (one value, or one per arm and hand joint)")


def _joint_limits(model, numeric: str, option: str, given, names: list[str], joint_ids: np.ndarray,
                  all_names: list[str]) -> np.ndarray | None:
    """Per q entry: ``given`` (one value or one per joint), else the model's ``numeric`` (one value per model
    joint), else None."""
    if given is None:
        try:
            data = np.asarray(model.numeric(numeric).data, float)
        except KeyError:
            return None
        if len(data) != model.njnt:
            raise RobotModelError(_numeric_mismatch(len(data), all_names, numeric, option))
        out = data[joint_ids]
    else:
        try:
            out = np.broadcast_to(np.asarray(given, float), (len(names),)).copy()
        except (TypeError, ValueError) as e:
            raise RobotModelError(f"{option} must be one number or {len(names)} numbers (one per joint, in "
                                  f"q order), got {given!r}") from e
    if np.any(~np.isfinite(out)) or np.any(out <= 0):
        raise RobotModelError(f"{option.replace('_', ' ')}s must be finite and positive, got {out}")
    return out


def load_robot(
    path_or_spec=None,
    arm_joints: Sequence[str] | None = None,
    hand_joints: Sequence[str] | None = None,
    velocity_limit: float | Sequence[float] | None = None,
    seed: int = 0,
    unchecked_links: Sequence[str] = (),
    acceleration_limit: float | Sequence[float] | None = None,
    exclude_pairs: Sequence[tuple[str, str]] = (),
    padding: float = 0.0,
) -> Robot:
    """Loads an arm + hand robot.

    Args:
        path_or_spec: an MJCF or URDF path (``assemble.read_model``), MJCF text, an ``mujoco.MjSpec`` or an
            ``mujoco.MjModel``; ``None`` for the default UR5e-class arm with a 16-joint five-finger hand (22 joints).
        arm_joints: names of the arm joints, in q order. Required for models other than the default and those
            ``assemble`` wrote, which record them (one of the two groups may be left out; it then takes the
            remaining hinge and slide joints).
        hand_joints: names of the hand joints, in q order.
        velocity_limit: per-joint velocity limits (or one value for all); by default the model's
            ``camp_velocity_limit`` custom numeric, else pi rad/s.
        seed: seed of the configurations sampled to find self pairs that touch by construction.
        unchecked_links: names of moving links (bodies) whose geoms all have contype = conaffinity = 0, accepted
            although nothing checks them for collision; ``Robot.unchecked_links`` and every ``ValidationReport``
            list them. Without it such a link is refused.
        acceleration_limit: per-joint acceleration limits (or one value for all), for ``time_parameterize``; by
            default the model's ``camp_acceleration_limit`` custom numeric, else none (``Robot.acceleration_limit``
            is then None, and timing a trajectory asks for them).
        exclude_pairs: pairs of link (body) names whose capsules are not checked against each other, as an MJCF
            ``<exclude body1=... body2=...>``: for two links that cannot touch but whose conservative capsule
            covers do. Neither the planner nor the exact check then tests the pair; ``Robot.excluded_pairs`` lists
            them.
        padding: [m] added to every capsule's radius: positive for room the planner keeps around the robot, negative
            to shrink conservative covers (a start that only they put in contact can then plan; the exact check
            still judges the true geoms, so a plan never passes a collision). ``Robot.padding`` keeps it.

    Raises:
        RobotModelError: a missing file, an MJCF MuJoCo rejects, an unsupported robot geom, an arm or hand without
            collision geoms, a moving link without any that ``unchecked_links`` does not name.
        JointNameError: an unknown joint, a joint in both groups, a joint that is not a hinge or slide.
    """
    seed = checks.seed(seed)
    if isinstance(unchecked_links, (str, bytes, dict, set, frozenset)) or not hasattr(unchecked_links, "__iter__") \
            or not all(isinstance(n, str) for n in unchecked_links):
        raise RobotModelError(f"unchecked_links takes a list of link (body) names (() for none); got "
                              f"{type(unchecked_links).__name__} {unchecked_links!r}")
    unchecked_links = tuple(unchecked_links)   # a generator is read once
    default = path_or_spec is None
    if default:
        from camp_warp.robots.default_robot import ARM_JOINTS, hand_joint_names

        path_or_spec = default_robot_path()
        arm_joints = ARM_JOINTS if arm_joints is None else arm_joints
        hand_joints = hand_joint_names() if hand_joints is None else hand_joints
    model, source, mjcf = _compile(path_or_spec)
    if arm_joints is None and hand_joints is None:   # the split a model written by camp_warp.assemble records
        arm_joints, hand_joints = recorded_joints(model) or (None, None)
    arm, hand = _resolve_groups(model, arm_joints, hand_joints)
    names = arm + hand
    all_names = _joint_names(model)
    joint_ids = np.array([all_names.index(n) for n in names], int)
    qpos_adr = model.jnt_qposadr[joint_ids].astype(int)
    limited = model.jnt_limited[joint_ids].astype(bool)
    rng_lo = np.where(limited, model.jnt_range[joint_ids, 0], -2 * np.pi)
    rng_hi = np.where(limited, model.jnt_range[joint_ids, 1], 2 * np.pi)

    velocity = _joint_limits(model, "camp_velocity_limit", "velocity_limit", velocity_limit, names, joint_ids,
                             all_names)
    velocity_assumed = velocity is None
    if velocity_assumed:
        velocity = np.full(len(names), DEFAULT_VELOCITY_LIMIT)
    acceleration = _joint_limits(model, "camp_acceleration_limit", "acceleration_limit", acceleration_limit, names,
                                 joint_ids, all_names)
    slide = model.jnt_type[joint_ids] == mujoco.mjtJoint.mjJNT_SLIDE
    assumed = tuple(f"joint {names[k]!r}: range -2pi..2pi {'m' if slide[k] else 'rad'} (the model sets no limits)"
                    for k in np.flatnonzero(~limited)) + \
        ((f"every joint: velocity limit {DEFAULT_VELOCITY_LIMIT:.4g} rad/s (the model has no camp_velocity_limit "
          f"numeric and no velocity_limit= was given)",) if velocity_assumed else ())
    if assumed:
        import warnings

        advice = [a for a, needed in (("set range= on those joints in the MJCF", (~limited).any()),
                                      ("pass velocity_limit= (or add a camp_velocity_limit numeric)",
                                       velocity_assumed)) if needed]
        warnings.warn(f"load_robot({source if not default else 'default'}) assumed limits the model does not give: "
                      + "; ".join(assumed) + ". To state them, " + " and ".join(advice) + " (Robot.assumed_limits "
                      "lists these).", AssumedLimitWarning, stacklevel=2)

    bodies = _robot_bodies(model, joint_ids)
    outside = [model.geom(g).name or f"geom{g}" for g in range(model.ngeom)
               if int(model.geom_bodyid[g]) not in bodies and (model.geom_contype[g] or model.geom_conaffinity[g])]
    if outside:
        raise RobotModelError(
            f"collision geoms {outside[:8]}{' ...' if len(outside) > 8 else ''} lie outside the robot's body tree "
            "(on the world body, such as a floor or table, or on other bodies): the planner would not see them but "
            "the exact check would; give them to the scene as obstacles, or set contype=conaffinity=0 on them"
        )
    for j in range(model.njnt):
        if int(model.jnt_bodyid[j]) in bodies and int(model.jnt_type[j]) not in _SUPPORTED_JOINTS:
            raise RobotModelError(
                f"robot joint {model.joint(j).name!r} is a {mujoco.mjtJoint(model.jnt_type[j]).name} joint; the "
                "robot's bodies may only carry hinge and slide joints"
            )
    body_dofs = np.zeros((model.nbody, len(names)), bool)
    for b in bodies:
        anc = set(_ancestors(model, int(b)))
        body_dofs[b] = [int(model.jnt_bodyid[j]) in anc for j in joint_ids]

    hand_bodies = sorted({b for b in bodies if any(body_dofs[b, len(arm):])} |
                         {int(model.body_parentid[model.jnt_bodyid[j]]) for j in joint_ids[len(arm):]})
    bare = _check_links(model, bodies, body_dofs, set(hand_bodies), unchecked_links)
    cb, cg, p0, p1, radius, ratios = _body_capsules(model, set(bodies.tolist()))
    padding = checks.real("padding", padding, low=-np.inf)
    if len(radius) and radius.min() + padding <= 0:
        raise RobotModelError(f"padding={padding:g} m leaves capsule {int(np.argmin(radius))} (radius "
                              f"{radius.min():.4g} m) without a radius: it must stay above -{radius.min():.4g} m")
    radius = radius + padding
    excluded = _named_excludes(model, exclude_pairs)
    pairs = _cached_self_pairs(model, cb, p0, p1, radius, qpos_adr, rng_lo, rng_hi, seed, excluded)

    sites, tips, palm = _sites(model, set(bodies.tolist()), set(hand_bodies), cb, p0, p1, radius)

    return Robot(
        model=model,
        joint_names=tuple(names),
        n_arm=len(arm),
        n_hand=len(hand),
        lower=rng_lo.astype(float),
        upper=rng_hi.astype(float),
        velocity_limit=velocity,
        acceleration_limit=acceleration,
        joint_ids=joint_ids,
        qpos_adr=qpos_adr,
        body_names=tuple(model.body(b).name for b in range(model.nbody)),
        body_dofs=body_dofs,
        capsule_body=cb.astype(np.int32),
        capsule_geom=cg.astype(np.int32),
        capsule_p0=p0,
        capsule_p1=p1,
        capsule_radius=radius,
        geom_volume_ratio=ratios,
        self_pairs=pairs,
        sites=sites,
        fingertip_sites=tips,
        palm_site=palm,
        unchecked_links=bare,
        assumed_limits=assumed,
        excluded_pairs=tuple((model.body(a).name, model.body(b).name) for a, b in sorted(excluded)),
        padding=padding,
        source="default" if default else source,
        mjcf=mjcf,
    )


def qpos_from_q(robot: Robot, q: np.ndarray) -> np.ndarray:
    """MuJoCo qpos rows (..., nq) for robot configurations q (..., n); other joints at qpos0."""
    q = np.asarray(q, float)
    out = np.broadcast_to(robot.model.qpos0, q.shape[:-1] + (robot.model.nq,)).copy()
    out[..., robot.qpos_adr] = q
    return out
