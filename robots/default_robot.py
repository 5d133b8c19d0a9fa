"""Builder of the default robot: a UR5e-class arm carrying a 16-joint five-finger hand.

The arm follows the public UR5e Denavit-Hartenberg parameters (body k holds joint k about its local z; body k+1
sits at (a_k, 0, d_k) rotated by Rx(alpha_k)). Its collision geometry is capsules sized like the real links,
including the shoulder and elbow offsets along the joint axes that DH folds into d4.

The hand is mounted on the tool flange with its frame: z along the fingers, x the palm normal (the side the fingers
flex towards), y across the palm from the little finger (-y) to the index finger (+y). Dimensions are those of an
adult human hand (palm 9 x 10 x 3 cm, phalanges 8-10 mm radius); the joint ranges are the active ranges of motion
of the human hand as published by the American Academy of Orthopaedic Surgeons (finger MCP -20..90 deg, PIP 0..110,
abduction +-20, thumb CMC opposition 0..70 and abduction 0..50, thumb MCP 0..60, IP -15..80). Every collision
geom is a capsule, so the capsule model of this robot is exact.

Run ``python -m camp_warp.robots.default_robot`` to regenerate ``ur5e_hand.xml``.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

XML_PATH = Path(__file__).with_name("ur5e_hand.xml")

# UR5e DH parameters (metres, radians).
DH_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
DH_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
ARM_VELOCITY_LIMIT = math.pi
HAND_VELOCITY_LIMIT = 2.0 * math.pi

# name, base position on the palm (palm frame), proximal length, distal length, abduction range
FINGERS = (
    ("index", (0.0, 0.030, 0.100), 0.045, 0.045, 0.35),
    ("middle", (0.0, 0.010, 0.102), 0.050, 0.050, 0.26),
    ("ring", (0.0, -0.010, 0.100), 0.047, 0.045, 0.26),
    ("little", (0.0, -0.030, 0.094), 0.038, 0.036, 0.35),
)
PROXIMAL_RADIUS = 0.0095
DISTAL_RADIUS = 0.0085
MCP_RANGE = (math.radians(-20.0), math.radians(90.0))
PIP_RANGE = (0.0, math.radians(110.0))
THUMB_JOINTS = (
    # name, axis in the thumb frame, range
    ("thumb_cmc_opposition", (0.0, 1.0, 0.0), (0.0, math.radians(70.0))),
    ("thumb_cmc_abduction", (1.0, 0.0, 0.0), (0.0, math.radians(50.0))),
)
THUMB_MCP_RANGE = (0.0, math.radians(60.0))
THUMB_IP_RANGE = (math.radians(-15.0), math.radians(80.0))


def _quat_rx(angle: float) -> list[float]:
    return [math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]


def _capsule(body, name, p0, p1, radius, rgba):
    g = body.add_geom()
    g.name = name
    g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    g.fromto = np.array([*p0, *p1], dtype=float)
    g.size = [radius, 0.0, 0.0]
    g.rgba = rgba
    return g


def _hinge(body, name, axis, lo, hi):
    j = body.add_joint()
    j.name = name
    j.type = mujoco.mjtJoint.mjJNT_HINGE
    j.axis = list(axis)
    j.range = [lo, hi]
    j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    j.armature = 0.01
    j.damping = [1.0, 0.0, 0.0]
    return j


ARM_RGBA = [0.55, 0.6, 0.65, 1.0]
HAND_RGBA = [0.85, 0.7, 0.55, 1.0]


def _build_arm(spec: mujoco.MjSpec):
    world = spec.worldbody
    base = world.add_body(name="base")
    _capsule(base, "base_col", (0, 0, 0.0), (0, 0, 0.02), 0.075, ARM_RGBA)

    # (body, capsules in the body frame) per link; offsets as on the real arm.
    link_capsules = [
        [((0, 0, 0.0), (0, 0, 0.1625 - 0.02), 0.062)],                     # shoulder column
        [((0, 0, 0.0), (0, 0, 0.138), 0.062),                              # shoulder joint housing
         ((0, 0, 0.138), (-0.425, 0, 0.138), 0.052)],                      # upper arm tube
        [((0, 0, 0.007), (0, 0, 0.138), 0.05),                             # elbow housing
         ((0, 0, 0.007), (-0.3922, 0, 0.007), 0.04)],                      # forearm tube
        [((0, 0, 0.0), (0, 0, 0.095), 0.045)],                             # wrist 1
        [((0, 0, 0.0), (0, 0, 0.055), 0.045)],                             # wrist 2
        [((0, 0, 0.0), (0, 0, 0.058), 0.04)],                              # wrist 3 up to the flange
    ]
    parent = base
    pos, quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    for k, name in enumerate(ARM_JOINTS):
        body = parent.add_body(name=f"{name}_link", pos=pos, quat=quat)
        j = _hinge(body, name, (0, 0, 1), -2 * math.pi, 2 * math.pi)
        j.armature = 0.1
        j.damping = [50.0, 0.0, 0.0]
        for i, (p0, p1, r) in enumerate(link_capsules[k]):
            _capsule(body, f"{name}_col{i}", p0, p1, r, ARM_RGBA)
        pos, quat = [DH_A[k], 0.0, DH_D[k]], _quat_rx(DH_ALPHA[k])
        parent = body
    flange = parent.add_site(name="flange", pos=[0, 0, DH_D[5]])
    flange.size = [0.005, 0, 0]
    return parent


def _build_hand(wrist):
    palm = wrist.add_body(name="palm", pos=[0, 0, DH_D[5]])
    for i, y in enumerate((-0.03, -0.01, 0.01, 0.03)):
        _capsule(palm, f"palm_col{i}", (0, y, 0.015), (0, y, 0.085), 0.015, HAND_RGBA)
    s = palm.add_site(name="palm_center", pos=[0.015, 0, 0.05])
    s.size = [0.005, 0, 0]

    # The thumb frame: z along the extended thumb (out of the index side, tilted 45 deg towards the fingers),
    # x the palm normal; opposition swings it in front of the palm, abduction towards the fingers.
    meta = palm.add_body(name="thumb_metacarpal", pos=[0.0, 0.032, 0.022], quat=_quat_rx(-math.pi / 4))
    for jname, axis, (lo, hi) in THUMB_JOINTS:
        _hinge(meta, jname, axis, lo, hi)
    _capsule(meta, "thumb_metacarpal_col", (0, 0, 0), (0, 0, 0.045), 0.010, HAND_RGBA)
    prox = meta.add_body(name="thumb_proximal", pos=[0, 0, 0.045])
    _hinge(prox, "thumb_mcp", (0, 1, 0), *THUMB_MCP_RANGE)
    _capsule(prox, "thumb_proximal_col", (0, 0, 0), (0, 0, 0.032), PROXIMAL_RADIUS, HAND_RGBA)
    dist = prox.add_body(name="thumb_distal", pos=[0, 0, 0.032])
    _hinge(dist, "thumb_ip", (0, 1, 0), *THUMB_IP_RANGE)
    _capsule(dist, "thumb_distal_col", (0, 0, 0), (0, 0, 0.024), DISTAL_RADIUS, HAND_RGBA)
    s = dist.add_site(name="thumb_tip", pos=[0, 0, 0.024 + DISTAL_RADIUS])
    s.size = [0.004, 0, 0]


    for name, base, l1, l2, abd in FINGERS:
        prox = palm.add_body(name=f"{name}_proximal", pos=list(base))
        _hinge(prox, f"{name}_abduction", (1, 0, 0), -abd, abd)
        _hinge(prox, f"{name}_mcp", (0, 1, 0), *MCP_RANGE)
        _capsule(prox, f"{name}_proximal_col", (0, 0, 0), (0, 0, l1), PROXIMAL_RADIUS, HAND_RGBA)
        dist = prox.add_body(name=f"{name}_distal", pos=[0, 0, l1])
        _hinge(dist, f"{name}_pip", (0, 1, 0), *PIP_RANGE)
        _capsule(dist, f"{name}_distal_col", (0, 0, 0), (0, 0, l2), DISTAL_RADIUS, HAND_RGBA)
        s = dist.add_site(name=f"{name}_tip", pos=[0, 0, l2 + DISTAL_RADIUS])
        s.size = [0.004, 0, 0]

def hand_joint_names() -> tuple[str, ...]:
    """The 16 hand joints in the order of the model: thumb, then index, middle, ring, little."""
    thumb = tuple(j for j, _, _ in THUMB_JOINTS) + ("thumb_mcp", "thumb_ip")
    fingers = tuple(f"{f}_{j}" for f, *_ in FINGERS for j in ("abduction", "mcp", "pip"))
    return thumb + fingers


def build_spec() -> mujoco.MjSpec:
    """Builds the default arm + hand as an ``MjSpec``."""
    spec = mujoco.MjSpec()
    spec.modelname = "ur5e_hand"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = 0.002
    wrist = _build_arm(spec)
    _build_hand(wrist)
    # Velocity limits travel with the model, in joint order (the loader reads them back).
    names = ARM_JOINTS + hand_joint_names()
    vel = spec.add_numeric()
    vel.name = "camp_velocity_limit"
    vel.data = [ARM_VELOCITY_LIMIT] * len(ARM_JOINTS) + [HAND_VELOCITY_LIMIT] * (len(names) - len(ARM_JOINTS))
    return spec


def write_xml(path: Path = XML_PATH) -> str:
    spec = build_spec()
    model = spec.compile()
    names = tuple(model.joint(i).name for i in range(model.njnt))
    assert names == ARM_JOINTS + hand_joint_names(), names
    xml = spec.to_xml()
    header = ("<!-- Generated by camp_warp/robots/default_robot.py (python -m camp_warp.robots.default_robot); "
              "edit the builder, not this file. -->\n")
    path.write_text(header + xml)
    return header + xml


if __name__ == "__main__":
    write_xml()
    print(f"wrote {XML_PATH}")
