"""How far capsule covers reach beyond their geoms (camp_warp/tightness.py), against MuJoCo and float64 NumPy."""

import warnings

import numpy as np
import pytest
from conftest import MENAGERIE

import camp_warp as cw
from camp_warp.tightness import _surface, cover_tightness

BOX_ROBOT = """<mujoco model="boxes"><compiler angle="radian"/>
  <worldbody><body name="base"><geom name="base" type="box" size="0.06 0.05 0.03"/>
    <body name="link" pos="0 0 0.05" quat="0.96 0.1 0.2 0.1"><joint name="a" axis="0 0 1" range="-2 2"/>
      <geom name="slab" type="box" size="0.08 0.02 0.01" pos="0.05 0 0" quat="0.9 0 0.3 0.1"/>
      <body name="tip" pos="0.15 0 0"><joint name="h" axis="0 1 0" range="-1 1"/>
        <geom name="finger" type="capsule" fromto="0 0 0 0.05 0 0" size="0.01"/></body></body></body>
  </worldbody></mujoco>"""


def _box_distance(x, centre, rot, half):
    """Float64 distance from world points x to a box (centre, rotation, half sizes); 0 inside."""
    local = (x - centre) @ rot
    return np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=1)


def test_capsules_are_their_own_covers():
    rows = cover_tightness(cw.load_robot(), samples=300)
    assert rows and all(r.overshoot < 1e-6 and r.within for r in rows)


def test_box_overshoot_matches_a_numpy_measure_of_the_same_covers():
    """The boxes' covers measured by MuJoCo agree with float64 NumPy distances from many more points of the same
    capsules' surfaces to the boxes (the capsule geom is its own cover)."""
    import mujoco

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = cw.load_robot(BOX_ROBOT, arm_joints=["a"], hand_joints=["h"])
    rows = {r.geom: r for r in cover_tightness(robot, samples=4000)}
    assert rows["finger"].overshoot < 1e-6
    data = mujoco.MjData(robot.model)
    mujoco.mj_kinematics(robot.model, data)
    rng = np.random.default_rng(1)
    for name in ("base", "slab"):
        g = robot.model.geom(name).id
        caps = np.flatnonzero(robot.capsule_geom == g)
        b = int(robot.capsule_body[caps[0]])
        rot, pos = data.xmat[b].reshape(3, 3), data.xpos[b]
        ends = [(robot.capsule_p0[k] @ rot.T + pos, robot.capsule_p1[k] @ rot.T + pos, robot.capsule_radius[k])
                for k in caps]
        points = np.concatenate([_surface(a, c, float(r), 20000, rng) for a, c, r in ends])
        far = _box_distance(points, data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), robot.model.geom_size[g])
        # A point of one capsule's surface inside another capsule is not on the cover's surface: leave those out.
        for a, c, r in ends:
            t = np.clip(((points - a) @ (c - a)) / max((c - a) @ (c - a), 1e-300), 0, 1)
            far[np.linalg.norm(points - (a + t[:, None] * (c - a)), axis=1) < r * (1 - 1e-9)] = 0.0
        assert rows[name].overshoot == pytest.approx(far.max(), abs=5e-4), name
        assert rows[name].bound == pytest.approx(max(0.003, 0.1 * 2 * robot.model.geom_size[g].min()))


@pytest.mark.skipif(not MENAGERIE.is_dir(), reason="../shared/robots/menagerie is absent")
def test_menagerie_covers_are_measured_per_geom(menagerie_robot):
    rows = cover_tightness(menagerie_robot, samples=200)
    assert len(rows) == len(set(menagerie_robot.capsule_geom.tolist()))
    assert all(r.overshoot >= 0 and r.bound >= 0.003 for r in rows)


def test_padding_is_not_counted_as_overshoot():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = cw.load_robot(BOX_ROBOT, arm_joints=["a"], hand_joints=["h"])
        padded = cw.load_robot(BOX_ROBOT, arm_joints=["a"], hand_joints=["h"], padding=0.002)
    a, b = cover_tightness(plain, samples=500), cover_tightness(padded, samples=500)
    assert [r.geom for r in a] == [r.geom for r in b]
    for x, y in zip(a, b):
        assert y.overshoot == pytest.approx(x.overshoot, abs=1e-12), x.geom
