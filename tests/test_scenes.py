import mujoco
import numpy as np
import pytest

import camp_warp as cw
from conftest import cached_scene
from camp_warp.robot import qpos_from_q
from camp_warp.scenes.tasks import BALL_BOX_COLLAR, CONSTRAINED_TASKS, POSTURES

SEEDS = range(20)
scene = cached_scene


class MujocoChecker:
    """Independent collision check on the written MJCF: mj_geomDistance over every robot x obstacle geom pair
    (blind to contype/conaffinity) and over the robot's self pairs."""

    def __init__(self, sc):
        self.model = mujoco.MjModel.from_xml_string(sc.to_mjcf())
        self.data = mujoco.MjData(self.model)
        self.robot = sc.robot
        names = [self.model.geom(g).name for g in range(self.model.ngeom)]
        self.obstacles = [g for g, n in enumerate(names) if n.startswith("obstacle_")]
        self.robot_geoms = [g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] != 0]
        geom_of = [names.index(sc.robot.model.geom(int(g)).name) for g in sc.robot.capsule_geom]
        self.self_pairs = [(geom_of[a], geom_of[b]) for a, b in sc.robot.self_pairs]

    def clearance(self, q):
        self.data.qpos[:] = qpos_from_q(self.robot, q)
        mujoco.mj_kinematics(self.model, self.data)
        m, d = self.model, self.data
        env = min(mujoco.mj_geomDistance(m, d, g, o, 1.0, None) for g in self.robot_geoms for o in self.obstacles)
        own = min(mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in self.self_pairs)
        return env, own

    def free(self, q):
        env, own = self.clearance(q)
        return env > 0 and own > 0


def test_task_names():
    assert cw.TASKS == ("wall_traversal", "multi_sphere_avoidance", "narrow_passage_traversal",
                        "ball_in_box_pregrasp", "display_button_press", "cabinet_cylinder_pregrasp")
    with pytest.raises(cw.TaskError, match="wall_traversal"):
        cw.make_scene("wall", 0)
    for seed in (-1, 1.7, "3", None):
        with pytest.raises(cw.InputError, match=f"seed must be an integer >= 0, got {seed!r}"):
            cw.make_scene("wall_traversal", seed)
    with pytest.raises(cw.TaskError, match=r"unknown task \['wall_traversal'\]"):
        cw.make_scene(["wall_traversal"], 0)
    with pytest.raises(cw.TaskError, match="robot must be a Robot .* got str 'default'"):
        cw.make_scene("wall_traversal", 0, robot="default")


@pytest.mark.parametrize("task", cw.TASKS)
def test_reproducible(task):
    a, b = scene(task, 3), cw.make_scene(task, 3)
    assert np.array_equal(a.q_goal, b.q_goal) and np.array_equal(a.witness, b.witness)
    assert [(o.type, o.pos.tolist(), o.size.tolist()) for o in a.obstacles] == \
        [(o.type, o.pos.tolist(), o.size.tolist()) for o in b.obstacles]
    c = scene(task, 4)
    assert not np.allclose([o.pos for o in a.obstacles][0], [o.pos for o in c.obstacles][0])


def test_make_scenes_draws_the_scenes_of_make_scene_in_worker_processes(robot):
    tasks = ["wall_traversal", "ball_in_box_pregrasp", "display_button_press"]
    many = cw.make_scenes(tasks, [3, 4, 5], robot=robot, processes=2)
    for sc, task, seed in zip(many, tasks, [3, 4, 5]):
        one = scene(task, seed)
        assert (sc.task, sc.seed) == (task, seed) and sc.robot is robot
        assert np.array_equal(sc.q_goal, one.q_goal) and np.array_equal(sc.witness, one.witness)
        assert sc.obstacle_hash() == one.obstacle_hash() and sc.info == one.info
    assert [s.seed for s in cw.make_scenes("wall_traversal", [7, 8], processes=1)] == [7, 8]
    with pytest.raises(cw.TaskError, match="2 tasks for 3 seeds"):
        cw.make_scenes(tasks[:2], [1, 2, 3])
    with pytest.raises(cw.TaskError, match="unknown task 'wall'"):
        cw.make_scenes(["wall_traversal", "wall"], [1, 2])
    with pytest.raises(cw.TaskError, match="processes must be a positive integer"):
        cw.make_scenes("wall_traversal", [1], processes=0)
    with pytest.raises(cw.InputError, match="seed must be an integer >= 0"):
        cw.make_scenes("wall_traversal", [1, -2])


@pytest.mark.parametrize("task", cw.TASKS)
def test_scenes_are_free_by_mujoco(task):
    for seed in SEEDS:
        sc = scene(task, seed)
        assert sc.q_start.shape == sc.q_goal.shape == sc.witness.shape == (22,)
        assert np.all(sc.q_goal >= sc.robot.lower) and np.all(sc.q_goal <= sc.robot.upper)
        check = MujocoChecker(sc)
        for label, q in (("start", sc.q_start), ("goal", sc.q_goal), ("witness", sc.witness)):
            env, own = check.clearance(q)
            assert env > 0 and own > 0, (task, seed, label, env, own)
        env, _ = check.clearance(sc.witness)
        assert env <= 0.010 + 1e-4, (task, seed, "witness clearance over 10 mm", env)


@pytest.mark.parametrize("task", CONSTRAINED_TASKS)
def test_constrained_tasks_need_the_hand_to_move(task):
    for seed in SEEDS:
        sc = scene(task, seed)
        check = MujocoChecker(sc)
        line = [(1 - s) * sc.q_start + s * sc.q_goal for s in np.linspace(0, 1, 200)]
        assert not all(check.free(q) for q in line), (task, seed, "straight line is free")
        swapped = sc.witness.copy()
        swapped[sc.robot.n_arm:] = sc.q_start[sc.robot.n_arm:]
        assert not check.free(swapped), (task, seed, "witness free with the start hand")


def test_goal_postures():
    sc = scene("display_button_press", 0)
    assert np.allclose(sc.q_goal[6:], POSTURES["point"])
    sc = scene("ball_in_box_pregrasp", 0)
    assert np.allclose(sc.q_goal[6:], POSTURES["open"]) and np.allclose(sc.witness[6:], POSTURES["compact"])


def test_ball_box_collar_lines_the_rim_hole():
    """The collar under the rim is a straight tube flush with the rim's hole: the hand passes one passage as deep
    as rim and collar together, and the open goal hand still fits in it."""
    for seed in range(3):
        sc = scene("ball_in_box_pregrasp", seed)
        ob = {o.name: o for o in sc.obstacles}
        # The rim's hole, from its four plates: "left"/"right" bound it along x, "low"/"high" along y.
        x0 = ob["box_rim_left"].pos[0] + ob["box_rim_left"].size[0]
        x1 = ob["box_rim_right"].pos[0] - ob["box_rim_right"].size[0]
        y0 = ob["box_rim_low"].pos[1] + ob["box_rim_low"].size[1]
        y1 = ob["box_rim_high"].pos[1] - ob["box_rim_high"].size[1]
        np.testing.assert_allclose([x1 - x0, y1 - y0], sc.info["hole"], atol=1e-12)
        inner = {"front": ob["box_collar_front"].pos[0] + ob["box_collar_front"].size[0],
                 "back": ob["box_collar_back"].pos[0] - ob["box_collar_back"].size[0],
                 "right": ob["box_collar_right"].pos[1] + ob["box_collar_right"].size[1],
                 "left": ob["box_collar_left"].pos[1] - ob["box_collar_left"].size[1]}
        np.testing.assert_allclose(list(inner.values()), [x0, x1, y0, y1], atol=1e-12)
        rim_bottom = ob["box_rim_low"].pos[2] - ob["box_rim_low"].size[2]
        for side in inner:
            c = ob[f"box_collar_{side}"]
            assert c.pos[2] + c.size[2] == pytest.approx(rim_bottom, abs=1e-12)
            assert BALL_BOX_COLLAR[0] <= 2 * c.size[2] <= BALL_BOX_COLLAR[1]
            assert 2 * c.size[2] == pytest.approx(sc.info["collar_depth"], abs=1e-12)
        assert cw.world_distance(sc, sc.q_goal, device="cpu").min() > 0.003


def test_mjcf_joint_names_and_static_obstacles():
    sc = scene("cabinet_cylinder_pregrasp", 1)
    m = mujoco.MjModel.from_xml_string(sc.to_mjcf())
    assert tuple(m.joint(i).name for i in range(m.njnt)) == sc.robot.joint_names
    obs = [g for g in range(m.ngeom) if m.geom(g).name.startswith("obstacle_")]
    assert len(obs) == len(sc.obstacles)
    assert all(m.geom_bodyid[g] == 0 and m.geom_contype[g] and m.geom_conaffinity[g] for g in obs)


def test_world_distance_of_scene_matches_mujoco_at_the_witness():
    """In the slot, where the hand passes closest to the walls."""
    sc = scene("narrow_passage_traversal", 2)
    ours = cw.world_distance(sc, sc.witness, device="cpu").min()
    env, _ = MujocoChecker(sc).clearance(sc.witness)
    assert abs(ours - env) < 1e-4
