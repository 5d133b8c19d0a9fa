"""Trajectory kernels: VMP decoding, the objective's gradient with respect to the waypoints and the weights, Adam.

Shapes: C candidates, T waypoints, n joints, K basis functions (zero-padded to the larger of the arm and hand
bases). ``basis`` holds one (T, K) matrix per subsystem (0 arm, 1 hand); joint j uses ``joint_basis[j]``.
No atomics: every output element is written by exactly one thread, so results are deterministic on any device.
"""

import warp as wp

from camp_warp.kernels.distance import BOUND_SLACK, JOINT_HINGE, capsule_pair, obstacle_bound, segment_obstacle

wp.set_module_options({"enable_backward": False})


@wp.kernel
def decode_kernel(
    # Model:
    basis: wp.array3d(dtype=float),
    joint_basis: wp.array(dtype=int),
    phase: wp.array(dtype=float),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    # Data in:
    q0_in: wp.array2d(dtype=float),
    q1_in: wp.array2d(dtype=float),
    w_in: wp.array3d(dtype=float),
    # Data out:
    q_out: wp.array3d(dtype=float),
    q_raw_out: wp.array3d(dtype=float),
):
    """q_raw[c, t, j] = h(t) + sum_k basis[r(j), t, k] w[c, k, j], h linear between the endpoints; q is q_raw
    clamped to the joint limits (the gradient passes straight through the clamp; the limit penalty acts on q_raw)."""
    c, t, j = wp.tid()
    r = joint_basis[j]
    acc = q0_in[c, j] + phase[t] * (q1_in[c, j] - q0_in[c, j])
    for k in range(w_in.shape[1]):
        acc += basis[r, t, k] * w_in[c, k, j]
    q_raw_out[c, t, j] = acc
    q_out[c, t, j] = wp.clamp(acc, lower[j], upper[j])


@wp.kernel
def wrench_kernel(
    # Model:
    capsule_radius: wp.array(dtype=float),
    pairs: wp.array(dtype=wp.vec2i),
    # Scenes:
    item_scene: wp.array(dtype=int),
    obs_start: wp.array(dtype=int),
    obs_type: wp.array(dtype=int),
    obs_pos: wp.array(dtype=wp.vec3),
    obs_quat: wp.array(dtype=wp.quat),
    obs_size: wp.array(dtype=wp.vec3),
    obs_plane_start: wp.array(dtype=int),
    obs_planes: wp.array(dtype=wp.vec4),
    margin: float,
    # Data in:
    p0_in: wp.array2d(dtype=wp.vec3),
    p1_in: wp.array2d(dtype=wp.vec3),
    # Data out:
    penalty_out: wp.array2d(dtype=float),
    force_a_out: wp.array2d(dtype=wp.vec3),
    moment_a_out: wp.array2d(dtype=wp.vec3),
    force_b_out: wp.array2d(dtype=wp.vec3),
    moment_b_out: wp.array2d(dtype=wp.vec3),
):
    """Per (item, slot) the collision penalty sum (margin - d)^2 over every distance d below the margin, and its
    gradient as a wrench on each body involved: force F = sum w n and moment M = sum w (p x n), w = -2 (margin - d).

    Slots [0, ncapsule) are capsules against every obstacle of the item's scene (body a); the rest are the self
    pairs (a and b the pair's two capsules). The joint gradient is then axis . (M - anchor x F) for a hinge above
    the body, axis . F for a slide: one pass over the joints, whatever the number of obstacles.
    """
    i, k = wp.tid()
    ncap = p0_in.shape[1]
    pen = float(0.0)
    fa = wp.vec3(0.0)
    ma = wp.vec3(0.0)
    fb = wp.vec3(0.0)
    mb = wp.vec3(0.0)
    if k < ncap:
        s = item_scene[i]
        a = p0_in[i, k]
        b = p1_in[i, k]
        for o in range(obs_start[s], obs_start[s + 1]):
            # An obstacle surely beyond the margin adds nothing.
            bound = obstacle_bound(a, b, obs_type[o], obs_pos[o], obs_quat[o], obs_size[o], obs_planes,
                                   obs_plane_start[o], obs_plane_start[o + 1])
            if bound.bounded != 0 and bound.low - BOUND_SLACK > margin + capsule_radius[k]:
                continue
            hit = segment_obstacle(a, b, obs_type[o], obs_pos[o], obs_quat[o], obs_size[o], obs_planes,
                                   obs_plane_start[o], obs_plane_start[o + 1], 1)
            d = hit.dist - capsule_radius[k]
            if d < margin:
                pen += (margin - d) * (margin - d)
                w = -2.0 * (margin - d)
                fa += w * hit.normal
                ma += w * wp.cross(hit.point, hit.normal)
    else:
        pr = pairs[k - ncap]
        ph = capsule_pair(p0_in[i, pr[0]], p1_in[i, pr[0]], capsule_radius[pr[0]], p0_in[i, pr[1]],
                          p1_in[i, pr[1]], capsule_radius[pr[1]])
        d = ph.dist
        if d < margin:
            pen = (margin - d) * (margin - d)
            w = -2.0 * (margin - d)
            # d grows when b moves along n and when a moves against it.
            fb = w * ph.normal
            mb = w * wp.cross(ph.point_b, ph.normal)
            fa = -w * ph.normal
            ma = -w * wp.cross(ph.point_a, ph.normal)
    penalty_out[i, k] = pen
    force_a_out[i, k] = fa
    moment_a_out[i, k] = ma
    force_b_out[i, k] = fb
    moment_b_out[i, k] = mb


@wp.kernel
def active_slots_kernel(
    penalty: wp.array2d(dtype=float),     # (items, slots) from wrench_kernel
    active_out: wp.array2d(dtype=int),    # (items, slots): the penalised slots first, in increasing order
    nactive_out: wp.array(dtype=int),     # (items,) how many
):
    """Per item, the slots with a penalty. A slot without one has no distance below the margin ((margin - d)^2 is
    at least a float32 spacing squared, far from underflow for any margin above 1e-15 m), so its wrench is zero:
    the gradient can skip it without changing a bit, and loops over a few slots instead of all of them."""
    i = wp.tid()
    m = int(0)
    for k in range(penalty.shape[1]):
        if penalty[i, k] > 0.0:
            active_out[i, m] = k
            m += 1
    nactive_out[i] = m


@wp.func
def _wrench_rate(force: wp.vec3, moment: wp.vec3, jtype: int, anchor: wp.vec3, axis: wp.vec3) -> float:
    """Rate of the penalty for a unit speed of one joint carrying a body that feels (force, moment)."""
    if jtype == JOINT_HINGE:
        return wp.dot(axis, moment - wp.cross(anchor, force))
    return wp.dot(axis, force)


@wp.func
def _five_point(m: int) -> float:
    """Coefficients of the five-point second difference (-1, 16, -30, 16, -1), times 12."""
    if m == 0 or m == 4:
        return -1.0
    if m == 1 or m == 3:
        return 16.0
    return -30.0


@wp.kernel
def waypoint_grad_kernel(
    # Model:
    capsule_body: wp.array(dtype=int),
    pairs: wp.array(dtype=wp.vec2i),
    body_dofs: wp.array2d(dtype=wp.uint8),
    q_type: wp.array(dtype=int),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    vmax_step: wp.array(dtype=float),
    # Weights:
    cand_weights: wp.array2d(dtype=float),
    # Data in:
    q_in: wp.array3d(dtype=float),
    q_raw_in: wp.array3d(dtype=float),
    active_in: wp.array2d(dtype=int),
    nactive_in: wp.array(dtype=int),
    force_a_in: wp.array2d(dtype=wp.vec3),
    moment_a_in: wp.array2d(dtype=wp.vec3),
    force_b_in: wp.array2d(dtype=wp.vec3),
    moment_b_in: wp.array2d(dtype=wp.vec3),
    janchor_in: wp.array2d(dtype=wp.vec3),
    jaxis_in: wp.array2d(dtype=wp.vec3),
    # Data out:
    grad_out: wp.array3d(dtype=float),
):
    """dJ/dq[c, t, j] for the quality, collision and limit terms.

    cand_weights[c] = (lambda_qual, lambda_col, lambda_limit). Quality: sum of squared adjacent differences plus
    squared five-point accelerations. Collision: the wrenches of ``wrench_kernel``. Limits: squared violations of the joint range and of the per-step velocity bound.
    """
    c, t, j = wp.tid()
    T = q_in.shape[1]
    lq = cand_weights[c, 0]
    lc = cand_weights[c, 1]
    ll = cand_weights[c, 2]
    g = float(0.0)
    # Quality: adjacent differences, d/dq_t of sum_s (q_{s+1} - q_s)^2.
    if t > 0:
        g += 2.0 * (q_in[c, t, j] - q_in[c, t - 1, j])
    if t < T - 1:
        g -= 2.0 * (q_in[c, t + 1, j] - q_in[c, t, j])
    # Five-point accelerations a_s = (-q_{s-2} + 16 q_{s-1} - 30 q_s + 16 q_{s+1} - q_{s+2}) / 12, s in [2, T-3].
    for m in range(5):
        s = t + 2 - m   # q_t enters a_s with coefficient _five_point(m)
        if s >= 2 and s <= T - 3:
            a = float(0.0)
            for r in range(5):
                a += _five_point(r) * q_in[c, s - 2 + r, j]
            g += 2.0 * (a / 12.0) * (_five_point(m) / 12.0)
    g *= lq
    # Collision (environment and self), from the wrenches of the slots on the bodies this joint moves.
    item = c * T + t
    ncap = capsule_body.shape[0]
    jt = q_type[j]
    anchor = janchor_in[item, j]
    axis = jaxis_in[item, j]
    col = float(0.0)
    # Only the penalised slots, in slot order (``active_slots_kernel``): the others have zero wrenches, whose zero
    # rates would leave the sum as it is.
    for m in range(nactive_in[item]):
        k = active_in[item, m]
        if k < ncap:
            if body_dofs[capsule_body[k], j] != wp.uint8(0):
                col += _wrench_rate(force_a_in[item, k], moment_a_in[item, k], jt, anchor, axis)
        else:
            pr = pairs[k - ncap]
            if body_dofs[capsule_body[pr[0]], j] != wp.uint8(0):
                col += _wrench_rate(force_a_in[item, k], moment_a_in[item, k], jt, anchor, axis)
            if body_dofs[capsule_body[pr[1]], j] != wp.uint8(0):
                col += _wrench_rate(force_b_in[item, k], moment_b_in[item, k], jt, anchor, axis)
    g += lc * col
    # Limits.
    q = q_in[c, t, j]
    qr = q_raw_in[c, t, j]
    lim = 2.0 * wp.max(qr - upper[j], 0.0) - 2.0 * wp.max(lower[j] - qr, 0.0)
    if t > 0:
        dq = q - q_in[c, t - 1, j]
        lim += 2.0 * wp.max(dq - vmax_step[j], 0.0) - 2.0 * wp.max(-dq - vmax_step[j], 0.0)
    if t < T - 1:
        dq = q_in[c, t + 1, j] - q
        lim -= 2.0 * wp.max(dq - vmax_step[j], 0.0) - 2.0 * wp.max(-dq - vmax_step[j], 0.0)
    g += ll * lim
    grad_out[c, t, j] = g


@wp.kernel
def weight_grad_kernel(
    # Model:
    basis: wp.array3d(dtype=float),
    joint_basis: wp.array(dtype=int),
    n_basis: wp.array(dtype=int),
    # Weights:
    anchor: wp.array2d(dtype=float),
    # Data in:
    w_in: wp.array3d(dtype=float),
    w0_in: wp.array3d(dtype=float),
    qgrad_in: wp.array3d(dtype=float),
    # Data out:
    wgrad_out: wp.array3d(dtype=float),
):
    """dJ/dw[c, k, j] = sum_t basis[r(j), t, k] dJ/dq[c, t, j] + 2 anchor[c, r(j)] (w - w0); zero on padding."""
    c, k, j = wp.tid()
    r = joint_basis[j]
    if k >= n_basis[r]:
        wgrad_out[c, k, j] = 0.0
        return
    acc = float(0.0)
    for t in range(qgrad_in.shape[1]):
        acc += basis[r, t, k] * qgrad_in[c, t, j]
    wgrad_out[c, k, j] = acc + 2.0 * anchor[c, r] * (w_in[c, k, j] - w0_in[c, k, j])


@wp.kernel
def adam_kernel(
    lr: float,
    beta1: float,
    beta2: float,
    step: wp.array(dtype=int),
    grad_in: wp.array3d(dtype=float),
    m_io: wp.array3d(dtype=float),
    v_io: wp.array3d(dtype=float),
    w_io: wp.array3d(dtype=float),
):
    """One Adam step; ``step`` holds the 1-based iteration count (read on device, so graphs can replay it)."""
    c, k, j = wp.tid()
    g = grad_in[c, k, j]
    m = beta1 * m_io[c, k, j] + (1.0 - beta1) * g
    v = beta2 * v_io[c, k, j] + (1.0 - beta2) * g * g
    m_io[c, k, j] = m
    v_io[c, k, j] = v
    n = float(step[0])
    mh = m / (1.0 - wp.pow(beta1, n))
    vh = v / (1.0 - wp.pow(beta2, n))
    w_io[c, k, j] = w_io[c, k, j] - lr * mh / (wp.sqrt(vh) + 1.0e-8)


@wp.kernel
def increment_kernel(step: wp.array(dtype=int)):
    step[0] = step[0] + 1
