"""Signed distances from robot capsules to obstacle primitives and between robot capsules, with joint gradients.

A capsule is a segment swept by a ball, so its distance to a convex obstacle is min over the segment of the
obstacle's signed distance function, minus the radius. For spheres, capsules and planes the minimum is closed
form; for boxes and cylinders the SDF along the segment is convex, and a golden-section search finds it. The
gradient with respect to joint k follows from the envelope theorem: n . dp/dq_k at the closest point p, with n the
SDF gradient there (where two pieces of the SDF cross at the minimum, the blend of their normals that is level
along the segment), and dp/dq_k = axis_k x (p - anchor_k) for a hinge, axis_k for a slide.

The search costs 44 SDF values per box, cylinder or mesh; one value at the segment's midpoint bounds the result
(``obstacle_bound``), so the nearest-obstacle search and the optimiser's penalty skip the obstacles that cannot
matter, with a slack that keeps every result the same bit for bit.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

OBS_BOX = wp.constant(0)
OBS_SPHERE = wp.constant(1)
OBS_CAPSULE = wp.constant(2)
OBS_CYLINDER = wp.constant(3)
OBS_PLANE = wp.constant(4)
OBS_MESH = wp.constant(5)
JOINT_HINGE = wp.constant(3)
GOLDEN_ITERATIONS = wp.constant(40)
FAR = wp.constant(1.0e10)
# [m] An obstacle is skipped only where its distance bound clears the one it must beat by this much, far more
# than float32 rounding and the golden-section search's bracket, so that skipping never changes a result.
BOUND_SLACK = wp.constant(1.0e-3)
# [m] Offset along the segment at which the SDF's one-sided normals are read on either side of its minimum: far
# above the golden-section bracket (about 4e-9 of the segment) and float32 rounding, far below any obstacle feature.
CREASE_STEP = wp.constant(1.0e-5)


@wp.struct
class SegmentHit:
    dist: float      # distance from the segment (radius 0) to the obstacle's surface, negative inside
    point: wp.vec3   # closest point on the segment, world frame
    normal: wp.vec3  # gradient of dist with respect to that point, world frame: the obstacle's unit outward
    #                  normal there, or where two pieces of its SDF cross at the minimum, their (shorter) blend


@wp.func
def sdf_box(p: wp.vec3, half: wp.vec3) -> float:
    """Signed distance [m] from local point p to a box of half-extents ``half``."""
    d = wp.vec3(wp.abs(p[0]) - half[0], wp.abs(p[1]) - half[1], wp.abs(p[2]) - half[2])
    outside = wp.length(wp.vec3(wp.max(d[0], 0.0), wp.max(d[1], 0.0), wp.max(d[2], 0.0)))
    return outside + wp.min(wp.max(d[0], wp.max(d[1], d[2])), 0.0)


@wp.func
def sdf_box_grad(p: wp.vec3, half: wp.vec3) -> wp.vec3:
    """Unit gradient of ``sdf_box`` at p."""
    d = wp.vec3(wp.abs(p[0]) - half[0], wp.abs(p[1]) - half[1], wp.abs(p[2]) - half[2])
    s = wp.vec3(wp.sign(p[0]), wp.sign(p[1]), wp.sign(p[2]))
    if d[0] > 0.0 or d[1] > 0.0 or d[2] > 0.0:
        o = wp.vec3(wp.max(d[0], 0.0) * s[0], wp.max(d[1], 0.0) * s[1], wp.max(d[2], 0.0) * s[2])
        return wp.normalize(o)
    if d[0] >= d[1] and d[0] >= d[2]:
        return wp.vec3(s[0], 0.0, 0.0)
    if d[1] >= d[2]:
        return wp.vec3(0.0, s[1], 0.0)
    return wp.vec3(0.0, 0.0, s[2])


@wp.func
def sdf_cylinder(p: wp.vec3, radius: float, half_height: float) -> float:
    """Signed distance from local point p to a z-axis cylinder."""
    dr = wp.sqrt(p[0] * p[0] + p[1] * p[1]) - radius
    dz = wp.abs(p[2]) - half_height
    outside = wp.sqrt(wp.max(dr, 0.0) * wp.max(dr, 0.0) + wp.max(dz, 0.0) * wp.max(dz, 0.0))
    return outside + wp.min(wp.max(dr, dz), 0.0)


@wp.func
def sdf_cylinder_grad(p: wp.vec3, radius: float, half_height: float) -> wp.vec3:
    """Unit gradient of ``sdf_cylinder`` at p."""
    rxy = wp.sqrt(p[0] * p[0] + p[1] * p[1])
    radial = wp.vec3(1.0, 0.0, 0.0)
    if rxy > 1.0e-12:
        radial = wp.vec3(p[0] / rxy, p[1] / rxy, 0.0)
    axial = wp.vec3(0.0, 0.0, wp.sign(p[2]))
    dr = rxy - radius
    dz = wp.abs(p[2]) - half_height
    if dr > 0.0 or dz > 0.0:
        return wp.normalize(radial * wp.max(dr, 0.0) + axial * wp.max(dz, 0.0))
    if dr >= dz:
        return radial
    return axial


@wp.func
def closest_segment_segment(p0: wp.vec3, p1: wp.vec3, q0: wp.vec3, q1: wp.vec3) -> wp.vec2:
    """Parameters (s, t) in [0, 1] of the closest points of segments p0-p1 and q0-q1."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = wp.dot(d1, d1)
    e = wp.dot(d2, d2)
    f = wp.dot(d2, r)
    c = wp.dot(d1, r)
    b = wp.dot(d1, d2)
    eps = 1.0e-14
    s = float(0.0)
    t = float(0.0)
    if a <= eps and e <= eps:
        return wp.vec2(0.0, 0.0)
    if a <= eps:
        return wp.vec2(0.0, wp.clamp(f / e, 0.0, 1.0))
    if e <= eps:
        return wp.vec2(wp.clamp(-c / a, 0.0, 1.0), 0.0)
    denom = a * e - b * b
    if denom > eps * a * e:
        s = wp.clamp((b * f - c * e) / denom, 0.0, 1.0)
    t = (b * s + f) / e
    if t < 0.0 or t > 1.0:
        t = wp.clamp(t, 0.0, 1.0)
        s = wp.clamp((b * t - c) / a, 0.0, 1.0)
    return wp.vec2(s, t)


@wp.func
def sdf_polytope(p: wp.vec3, planes: wp.array(dtype=wp.vec4), start: int, end: int) -> float:
    """Largest signed plane distance max_i(n_i . p - d_i) of a convex polytope given by its face planes.

    Exact inside and in front of a face; smaller than the true distance near edges and corners outside, so a
    collision check on it is conservative.
    """
    best = float(-1.0e10)
    for i in range(start, end):
        pl = planes[i]
        best = wp.max(best, pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] - pl[3])
    return best


@wp.func
def sdf_polytope_grad(p: wp.vec3, planes: wp.array(dtype=wp.vec4), start: int, end: int) -> wp.vec3:
    """Normal of the face plane that attains ``sdf_polytope`` at p."""
    best = float(-1.0e10)
    n = wp.vec3(0.0, 0.0, 1.0)
    for i in range(start, end):
        pl = planes[i]
        v = pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] - pl[3]
        if v > best:
            best = v
            n = wp.vec3(pl[0], pl[1], pl[2])
    return n


@wp.struct
class PairHit:
    dist: float      # signed distance between the two capsules
    point_a: wp.vec3  # closest point on the first capsule's segment
    point_b: wp.vec3  # closest point on the second capsule's segment
    normal: wp.vec3  # unit vector from a towards b


@wp.func
def capsule_pair(a0: wp.vec3, a1: wp.vec3, ra: float, b0: wp.vec3, b1: wp.vec3, rb: float) -> PairHit:
    """Closest approach of two capsules (segments a0-a1 and b0-b1 with radii ra, rb)."""
    st = closest_segment_segment(a0, a1, b0, b1)
    hit = PairHit()
    hit.point_a = a0 + (a1 - a0) * st[0]
    hit.point_b = b0 + (b1 - b0) * st[1]
    diff = hit.point_b - hit.point_a
    dlen = wp.length(diff)
    hit.normal = wp.vec3(0.0, 0.0, 1.0)
    if dlen > 1.0e-12:
        hit.normal = diff / dlen
    hit.dist = dlen - ra - rb
    return hit


@wp.func
def _local_sdf(p: wp.vec3, otype: int, size: wp.vec3, planes: wp.array(dtype=wp.vec4), pstart: int,
               pend: int) -> float:
    if otype == OBS_BOX:
        return sdf_box(p, size)
    if otype == OBS_MESH:
        return sdf_polytope(p, planes, pstart, pend)
    return sdf_cylinder(p, size[0], size[1])


@wp.func
def _local_sdf_grad(p: wp.vec3, otype: int, size: wp.vec3, planes: wp.array(dtype=wp.vec4), pstart: int,
                    pend: int) -> wp.vec3:
    if otype == OBS_BOX:
        return sdf_box_grad(p, size)
    if otype == OBS_MESH:
        return sdf_polytope_grad(p, planes, pstart, pend)
    return sdf_cylinder_grad(p, size[0], size[1])


@wp.struct
class ObstacleBound:
    low: float       # the segment's signed distance to the obstacle is at least this
    high: float      # ... and at most this
    bounded: int     # 0 for spheres, capsules and planes (closed form anyway): low and high are -FAR and FAR


@wp.func
def obstacle_bound(a: wp.vec3, b: wp.vec3, otype: int, opos: wp.vec3, oquat: wp.quat, size: wp.vec3,
                   planes: wp.array(dtype=wp.vec4), pstart: int, pend: int) -> ObstacleBound:
    """Bounds on segment a-b's signed distance to a box, cylinder or convex mesh from one SDF value, where the
    golden-section search takes 44: the SDF is 1-Lipschitz, so its minimum over the segment lies within half the
    segment's length below its value f at the midpoint, and at most f."""
    out = ObstacleBound()
    out.low = -FAR
    out.high = FAR
    out.bounded = 0
    if otype == OBS_BOX or otype == OBS_CYLINDER or otype == OBS_MESH:
        la = wp.quat_rotate_inv(oquat, a - opos)
        lb = wp.quat_rotate_inv(oquat, b - opos)
        f = _local_sdf(0.5 * (la + lb), otype, size, planes, pstart, pend)
        out.low = f - 0.5 * wp.length(lb - la)
        out.high = f
        out.bounded = 1
    return out


@wp.func
def segment_obstacle(
    a: wp.vec3,
    b: wp.vec3,
    otype: int,
    opos: wp.vec3,
    oquat: wp.quat,
    size: wp.vec3,
    planes: wp.array(dtype=wp.vec4),
    pstart: int,
    pend: int,
    exact_creases: int,
) -> SegmentHit:
    """Closest approach of segment a-b (world) to one obstacle primitive (or convex mesh, by its face planes).

    With ``exact_creases`` 0 the normal is the SDF's at the closest point even where two of its pieces cross
    there: not the distance's gradient, but a direction out of the obstacle that never vanishes (see
    ``world_distance_device``)."""
    la = wp.quat_rotate_inv(oquat, a - opos)
    lb = wp.quat_rotate_inv(oquat, b - opos)
    hit = SegmentHit()
    lp = la
    ln = wp.vec3(0.0, 0.0, 1.0)
    dist = float(0.0)
    if otype == OBS_SPHERE or otype == OBS_CAPSULE:
        h = float(0.0)
        if otype == OBS_CAPSULE:
            h = size[1]
        st = closest_segment_segment(la, lb, wp.vec3(0.0, 0.0, -h), wp.vec3(0.0, 0.0, h))
        lp = la + (lb - la) * st[0]
        lq = wp.vec3(0.0, 0.0, -h + 2.0 * h * st[1])
        diff = lp - lq
        dlen = wp.length(diff)
        if dlen > 1.0e-12:
            ln = diff / dlen
        dist = dlen - size[0]
    elif otype == OBS_PLANE:
        lp = la
        if lb[2] < la[2]:
            lp = lb
        dist = lp[2]
    else:
        # Golden-section search of the convex function t -> sdf(a + t (b - a)).
        g = float(0.6180339887)
        lo = float(0.0)
        hi = float(1.0)
        x1 = hi - g * (hi - lo)
        x2 = lo + g * (hi - lo)
        f1 = _local_sdf(la + (lb - la) * x1, otype, size, planes, pstart, pend)
        f2 = _local_sdf(la + (lb - la) * x2, otype, size, planes, pstart, pend)
        for _it in range(GOLDEN_ITERATIONS):
            if f1 < f2:
                hi = x2
                x2 = x1
                f2 = f1
                x1 = hi - g * (hi - lo)
                f1 = _local_sdf(la + (lb - la) * x1, otype, size, planes, pstart, pend)
            else:
                lo = x1
                x1 = x2
                f1 = f2
                x2 = lo + g * (hi - lo)
                f2 = _local_sdf(la + (lb - la) * x2, otype, size, planes, pstart, pend)
        t = 0.5 * (lo + hi)
        lp = la + (lb - la) * t
        dist = _local_sdf(lp, otype, size, planes, pstart, pend)
        # The minimum of a convex function on [0, 1] may sit at an end the bracket approaches only slowly.
        fa = _local_sdf(la, otype, size, planes, pstart, pend)
        fb = _local_sdf(lb, otype, size, planes, pstart, pend)
        interior = int(1)
        if fa < dist:
            lp = la
            dist = fa
            interior = 0
        if fb < dist:
            lp = lb
            dist = fb
            interior = 0
        ln = _local_sdf_grad(lp, otype, size, planes, pstart, pend)
        # Inside a box or cylinder, and anywhere for a mesh's face planes, the SDF is a maximum of smooth pieces,
        # and the minimum over the segment often sits where two of them cross, with one slope down and one up
        # along the segment. There the distance's gradient is not either piece's normal but the combination
        # lam n- + (1 - lam) n+ whose slope along the segment is zero (the envelope theorem for min over t of
        # max(f-, f+)). At a smooth minimum the same rule gives the normal there, to second order in the step.
        u = lb - la
        length = wp.length(u)
        if exact_creases != 0 and interior == 1 and length > 1.0e-6:
            step = CREASE_STEP / length
            gm = _local_sdf_grad(la + u * wp.max(t - step, 0.0), otype, size, planes, pstart, pend)
            gp = _local_sdf_grad(la + u * wp.min(t + step, 1.0), otype, size, planes, pstart, pend)
            sm = wp.dot(gm, u)
            sp = wp.dot(gp, u)
            if sm < 0.0 and sp > 0.0:
                lam = sp / (sp - sm)
                ln = gm * lam + gp * (1.0 - lam)
    hit.dist = dist
    hit.point = opos + wp.quat_rotate(oquat, lp)
    hit.normal = wp.quat_rotate(oquat, ln)
    return hit


@wp.func
def capsule_clear(
    a: wp.vec3,
    b: wp.vec3,
    r: float,
    s: int,
    obs_start: wp.array(dtype=int),
    obs_type: wp.array(dtype=int),
    obs_pos: wp.array(dtype=wp.vec3),
    obs_quat: wp.array(dtype=wp.quat),
    obs_size: wp.array(dtype=wp.vec3),
    obs_plane_start: wp.array(dtype=int),
    obs_planes: wp.array(dtype=wp.vec4),
    obs_radius: wp.array(dtype=float),
    margin: float,
) -> int:
    """1 where the capsule a-b of radius r keeps more than ``margin`` from every obstacle of scene s: the verdict of
    the nearest obstacle's distance (``world_distance_kernel``) minus r > margin, with the obstacles whose one-value bounds decide it (beyond
    ``BOUND_SLACK`` either way) not searched, and a return at the first obstacle within the margin. First, the
    obstacles whose bounding ball is beyond the margin from the capsule's are passed over."""
    mid = 0.5 * (a + b)
    reach = 0.5 * wp.length(b - a) + r + margin + BOUND_SLACK
    for o in range(obs_start[s], obs_start[s + 1]):
        if wp.length(obs_pos[o] - mid) - obs_radius[o] > reach:
            continue
        bound = obstacle_bound(a, b, obs_type[o], obs_pos[o], obs_quat[o], obs_size[o], obs_planes,
                               obs_plane_start[o], obs_plane_start[o + 1])
        if bound.bounded != 0:
            if bound.low - r - BOUND_SLACK > margin:
                continue
            if bound.high - r + BOUND_SLACK <= margin:
                return 0
        hit = segment_obstacle(a, b, obs_type[o], obs_pos[o], obs_quat[o], obs_size[o], obs_planes,
                               obs_plane_start[o], obs_plane_start[o + 1], 0)
        if hit.dist - r <= margin:
            return 0
    return 1


@wp.func
def point_velocity(p: wp.vec3, k: int, jtype: wp.array(dtype=int), anchor: wp.vec3, axis: wp.vec3) -> wp.vec3:
    """dp/dq_k for a point p rigidly attached below joint k."""
    if jtype[k] == JOINT_HINGE:
        return wp.cross(axis, p - anchor)
    return axis


@wp.kernel
def world_distance_kernel(
    # Model:
    capsule_body: wp.array(dtype=int),
    capsule_radius: wp.array(dtype=float),
    body_dofs: wp.array2d(dtype=wp.uint8),
    q_type: wp.array(dtype=int),
    # Scenes:
    item_scene: wp.array(dtype=int),
    obs_start: wp.array(dtype=int),
    obs_type: wp.array(dtype=int),
    obs_pos: wp.array(dtype=wp.vec3),
    obs_quat: wp.array(dtype=wp.quat),
    obs_size: wp.array(dtype=wp.vec3),
    obs_plane_start: wp.array(dtype=int),
    obs_planes: wp.array(dtype=wp.vec4),
    # Data in:
    p0_in: wp.array2d(dtype=wp.vec3),
    p1_in: wp.array2d(dtype=wp.vec3),
    janchor_in: wp.array2d(dtype=wp.vec3),
    jaxis_in: wp.array2d(dtype=wp.vec3),
    compute_grad: int,
    grad_below: float,
    exact_below: float,
    exact_creases: int,
    # Data out:
    dist_out: wp.array2d(dtype=float),
    obstacle_out: wp.array2d(dtype=int),
    grad_out: wp.array3d(dtype=float),
):
    """Per (item, capsule): signed distance to the nearest obstacle of the item's scene, and d dist / d q.

    A distance up to ``exact_below`` is exact; a larger one is only known to be larger (an obstacle surely beyond
    it is not measured), which is all a check against that margin reads. The gradient rows of capsules at least
    ``grad_below`` away are not written: a penalty that ends at that distance reads no more, and on the CPU
    writing them cost more than the distances."""
    i, c = wp.tid()
    s = item_scene[i]
    a = p0_in[i, c]
    b = p1_in[i, c]
    # The nearest obstacle is at most ``high`` away (or, if not, beyond the exact range); one whose lower bound is
    # beyond that, or beyond the nearest found so far, cannot be the first nearest within it and is not measured.
    r = capsule_radius[c]
    high = exact_below + r
    for o in range(obs_start[s], obs_start[s + 1]):
        high = wp.min(high, obstacle_bound(a, b, obs_type[o], obs_pos[o], obs_quat[o], obs_size[o], obs_planes,
                                           obs_plane_start[o], obs_plane_start[o + 1]).high)
    best = SegmentHit()
    best.dist = FAR
    best_o = int(-1)
    for o in range(obs_start[s], obs_start[s + 1]):
        bound = obstacle_bound(a, b, obs_type[o], obs_pos[o], obs_quat[o], obs_size[o], obs_planes,
                               obs_plane_start[o], obs_plane_start[o + 1])
        if bound.bounded != 0 and bound.low - BOUND_SLACK > wp.min(high, best.dist):
            continue
        hit = segment_obstacle(a, b, obs_type[o], obs_pos[o], obs_quat[o], obs_size[o], obs_planes,
                               obs_plane_start[o], obs_plane_start[o + 1], exact_creases)
        if hit.dist < best.dist:
            best = hit
            best_o = o - obs_start[s]
    dist_out[i, c] = best.dist - r
    obstacle_out[i, c] = best_o
    if compute_grad != 0 and best.dist - r < grad_below:
        body = capsule_body[c]
        for k in range(q_type.shape[0]):
            g = float(0.0)
            if best_o >= 0 and body_dofs[body, k] != wp.uint8(0):
                g = wp.dot(best.normal, point_velocity(best.point, k, q_type, janchor_in[i, k], jaxis_in[i, k]))
            grad_out[i, c, k] = g


@wp.kernel
def self_distance_kernel(
    # Model:
    capsule_body: wp.array(dtype=int),
    capsule_radius: wp.array(dtype=float),
    body_dofs: wp.array2d(dtype=wp.uint8),
    q_type: wp.array(dtype=int),
    pairs: wp.array(dtype=wp.vec2i),
    # Data in:
    p0_in: wp.array2d(dtype=wp.vec3),
    p1_in: wp.array2d(dtype=wp.vec3),
    janchor_in: wp.array2d(dtype=wp.vec3),
    jaxis_in: wp.array2d(dtype=wp.vec3),
    compute_grad: int,
    grad_below: float,
    # Data out:
    dist_out: wp.array2d(dtype=float),
    grad_out: wp.array3d(dtype=float),
):
    """Per (item, self pair): signed distance between the two capsules, and its gradient; the gradient rows of pairs
    at least ``grad_below`` apart are not written."""
    i, k = wp.tid()
    ca = pairs[k][0]
    cb = pairs[k][1]
    hit = capsule_pair(p0_in[i, ca], p1_in[i, ca], capsule_radius[ca], p0_in[i, cb], p1_in[i, cb], capsule_radius[cb])
    pa = hit.point_a
    pb = hit.point_b
    n = hit.normal
    dist_out[i, k] = hit.dist
    if compute_grad != 0 and hit.dist < grad_below:
        body_a = capsule_body[ca]
        body_b = capsule_body[cb]
        for j in range(q_type.shape[0]):
            va = wp.vec3(0.0)
            vb = wp.vec3(0.0)
            if body_dofs[body_a, j] != wp.uint8(0):
                va = point_velocity(pa, j, q_type, janchor_in[i, j], jaxis_in[i, j])
            if body_dofs[body_b, j] != wp.uint8(0):
                vb = point_velocity(pb, j, q_type, janchor_in[i, j], jaxis_in[i, j])
            grad_out[i, k, j] = wp.dot(n, vb - va)
