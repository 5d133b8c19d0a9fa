"""Forward kinematics over MuJoCo's body tree, one thread per configuration.

Quaternions are Warp's (x, y, z, w); the host converts MuJoCo's (w, x, y, z) when it uploads the model.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

JOINT_HINGE = wp.constant(3)  # mujoco.mjtJoint.mjJNT_HINGE
JOINT_SLIDE = wp.constant(2)  # mujoco.mjtJoint.mjJNT_SLIDE


@wp.func
def fk_row(
    i: int,
    body_parent: wp.array(dtype=int),
    body_pos: wp.array(dtype=wp.vec3),
    body_quat: wp.array(dtype=wp.quat),
    body_jntadr: wp.array(dtype=int),
    body_jntnum: wp.array(dtype=int),
    jnt_type: wp.array(dtype=int),
    jnt_qidx: wp.array(dtype=int),
    jnt_pos: wp.array(dtype=wp.vec3),
    jnt_axis: wp.array(dtype=wp.vec3),
    jnt_qpos0: wp.array(dtype=float),
    q_in: wp.array2d(dtype=float),
    xpos_out: wp.array2d(dtype=wp.vec3),
    xquat_out: wp.array2d(dtype=wp.quat),
    janchor_out: wp.array2d(dtype=wp.vec3),
    jaxis_out: wp.array2d(dtype=wp.vec3),
    nbody: int,
):
    """Row i of ``fk_bodies_kernel``: the poses of configuration i's first ``nbody`` bodies (a body's parent comes
    before it, so they need no others), and their joints' world anchors and axes."""
    xpos_out[i, 0] = wp.vec3(0.0)
    xquat_out[i, 0] = wp.quat_identity()
    for b in range(1, nbody):
        p = body_parent[b]
        prot = xquat_out[i, p]
        pos = xpos_out[i, p] + wp.quat_rotate(prot, body_pos[b])
        rot = prot * body_quat[b]
        for k in range(body_jntnum[b]):
            j = body_jntadr[b] + k
            qi = jnt_qidx[j]
            axis = wp.normalize(wp.quat_rotate(rot, jnt_axis[j]))
            anchor = pos + wp.quat_rotate(rot, jnt_pos[j])
            delta = q_in[i, qi] - jnt_qpos0[j]
            if jnt_type[j] == JOINT_HINGE:
                rot = wp.normalize(wp.quat_from_axis_angle(axis, delta) * rot)
                pos = anchor - wp.quat_rotate(rot, jnt_pos[j])
            else:
                pos = pos + axis * delta
            janchor_out[i, qi] = anchor
            jaxis_out[i, qi] = axis
        xpos_out[i, b] = pos
        xquat_out[i, b] = rot


@wp.kernel
def fk_bodies_kernel(
    # Model:
    body_parent: wp.array(dtype=int),
    body_pos: wp.array(dtype=wp.vec3),
    body_quat: wp.array(dtype=wp.quat),
    body_jntadr: wp.array(dtype=int),
    body_jntnum: wp.array(dtype=int),
    jnt_type: wp.array(dtype=int),
    jnt_qidx: wp.array(dtype=int),
    jnt_pos: wp.array(dtype=wp.vec3),
    jnt_axis: wp.array(dtype=wp.vec3),
    jnt_qpos0: wp.array(dtype=float),
    # Data in:
    q_in: wp.array2d(dtype=float),
    # Data out:
    xpos_out: wp.array2d(dtype=wp.vec3),
    xquat_out: wp.array2d(dtype=wp.quat),
    janchor_out: wp.array2d(dtype=wp.vec3),
    jaxis_out: wp.array2d(dtype=wp.vec3),
):
    """Body poses (B, nbody) and each q entry's world joint anchor and axis (B, n)."""
    fk_row(wp.tid(), body_parent, body_pos, body_quat, body_jntadr, body_jntnum, jnt_type, jnt_qidx, jnt_pos,
           jnt_axis, jnt_qpos0, q_in, xpos_out, xquat_out, janchor_out, jaxis_out, body_parent.shape[0])


@wp.kernel
def frames_kernel(
    # Model:
    frame_body: wp.array(dtype=int),
    frame_pos: wp.array(dtype=wp.vec3),
    frame_quat: wp.array(dtype=wp.quat),
    # Data in:
    xpos_in: wp.array2d(dtype=wp.vec3),
    xquat_in: wp.array2d(dtype=wp.quat),
    # Data out:
    pos_out: wp.array2d(dtype=wp.vec3),
    quat_out: wp.array2d(dtype=wp.quat),
):
    """World poses (B, nframe) of frames fixed in bodies (geoms, sites)."""
    i, f = wp.tid()
    b = frame_body[f]
    pos_out[i, f] = xpos_in[i, b] + wp.quat_rotate(xquat_in[i, b], frame_pos[f])
    quat_out[i, f] = xquat_in[i, b] * frame_quat[f]


@wp.kernel
def capsules_kernel(
    # Model:
    capsule_body: wp.array(dtype=int),
    capsule_p0: wp.array(dtype=wp.vec3),
    capsule_p1: wp.array(dtype=wp.vec3),
    # Data in:
    xpos_in: wp.array2d(dtype=wp.vec3),
    xquat_in: wp.array2d(dtype=wp.quat),
    # Data out:
    p0_out: wp.array2d(dtype=wp.vec3),
    p1_out: wp.array2d(dtype=wp.vec3),
):
    """World capsule endpoints (B, ncapsule)."""
    i, c = wp.tid()
    b = capsule_body[c]
    rot = xquat_in[i, b]
    p0_out[i, c] = xpos_in[i, b] + wp.quat_rotate(rot, capsule_p0[c])
    p1_out[i, c] = xpos_in[i, b] + wp.quat_rotate(rot, capsule_p1[c])
