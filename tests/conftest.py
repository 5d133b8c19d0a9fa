import os

import portable_numerics

portable_numerics.apply()   # before NumPy loads: the same arithmetic on every x86-64 machine with AVX2

import copy  # noqa: E402
import dataclasses  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import warp as wp  # noqa: E402

import camp_warp as cw  # noqa: E402

# The UR5e and Allegro models live in ../shared beside the checkout (CAMP_WARP_MENAGERIE points elsewhere); the
# Kinova Gen3 and LEAP hand ship with the tests, with their licences (tests/data/menagerie).
MENAGERIE = Path(os.environ.get("CAMP_WARP_MENAGERIE",
                                Path(__file__).resolve().parents[2] / "shared" / "robots" / "menagerie"))
GEN3_LEAP = Path(__file__).resolve().parent / "data" / "menagerie"


def devices():
    wp.init()
    out = ["cpu"]
    if wp.is_cuda_available():
        out.append("cuda:0")
    return out


@pytest.fixture(scope="session")
def robot():
    return cw.load_robot()


def menagerie_spec():
    arm = mujoco.MjSpec.from_file(str(MENAGERIE / "ur5e.xml"))
    hand = mujoco.MjSpec.from_file(str(MENAGERIE / "allegro_right.xml"))
    arm.attach(hand, prefix="hand/", site=arm.site("hand_mount"))
    return arm


def gen3_leap_spec():
    """Menagerie's Kinova Gen3 with the LEAP right hand on its pinch site, visual geoms (and their meshes, which
    are not shipped) stripped."""
    from camp_warp.robot import strip_visual_geoms

    arm = strip_visual_geoms(mujoco.MjSpec.from_file(str(GEN3_LEAP / "kinova_gen3" / "gen3.xml")))
    hand = strip_visual_geoms(mujoco.MjSpec.from_file(str(GEN3_LEAP / "leap_hand" / "right_hand.xml")))
    arm.attach(hand, prefix="hand/", site=arm.site("pinch_site"))
    return arm


@pytest.fixture(scope="session")
def menagerie_robot():
    if not MENAGERIE.is_dir():
        pytest.skip("../shared/robots/menagerie is absent")
    spec = menagerie_spec()
    model = spec.compile()
    names = [model.joint(i).name for i in range(model.njnt)]
    return cw.load_robot(spec, arm_joints=names[:6], hand_joints=names[6:])


def random_q(robot, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi), (n, robot.n))


_SCENES = {}


def cached_scene(task, seed):
    """``cw.make_scene(task, seed)`` on the default robot, generated once per test run (a scene's IK takes about
    2 s on Warp's cpu device) and handed out as a copy whose arrays and info a test may change."""
    if (task, seed) not in _SCENES:
        _SCENES[task, seed] = cw.make_scene(task, seed)
    s = _SCENES[task, seed]
    return dataclasses.replace(s, q_start=s.q_start.copy(), q_goal=s.q_goal.copy(), witness=s.witness.copy(),
                               obstacles=copy.deepcopy(s.obstacles), info=copy.deepcopy(s.info))


# Small CAMP settings for tests that plan: few guides, iteration-limited (reproducible) searches, short stages.
SMALL = cw.PlanOptions(n_guides=2, guide_iterations=3000, guide_processes=1, hand_rounds=10, coarse_iterations=40,
                       fine_iterations=60, n_waypoints=100)
IDENTITY = np.array([1.0, 0, 0, 0])


def constructed_scene(robot, obstacles, q_start, q_goal):
    """A scene built by hand (its witness is its start)."""
    return cw.Scene("constructed", 0, robot, tuple(obstacles), q_start, q_goal, q_start)


def batch_checker(robot, scene):
    """The hand search's checker for one scene, on the CPU."""
    from camp_warp.checkers import NODE_MARGIN, Checker
    from camp_warp.io import put_obstacles

    return Checker(robot, put_obstacles([scene.obstacles], "cpu"), NODE_MARGIN, backend="batch")
