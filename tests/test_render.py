import numpy as np
import pytest
from PIL import Image

import camp_warp as cw
from conftest import cached_scene
from camp_warp.export import save_trajectory
from camp_warp.gl import render_images
from camp_warp.render import (MIN_HAND, _default_view, _qpos, covers_model, frame_coverage, gl_backend, plot_traces,
                              render_animation, render_covers, render_frames)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NO_GL = ("no OpenGL backend for MuJoCo's offscreen renderer: install the Debian packages libegl1, libegl-mesa0 "
         "and libgl1-mesa-dri (MUJOCO_GL=egl) or libosmesa6 (MUJOCO_GL=osmesa)")


@pytest.fixture(scope="module")
def scene():
    return cached_scene("wall_traversal", 0)


@pytest.fixture(scope="module")
def line(scene):
    return np.linspace(scene.q_start, scene.q_goal, 30)


@pytest.fixture(scope="module")
def gl():
    backend = gl_backend()
    if backend is None:
        pytest.skip(NO_GL)
    return backend


def assert_not_blank(image: Image.Image, min_colours: int = 20):
    pixels = np.asarray(image.convert("RGB"), dtype=float)
    assert pixels.std() > 10.0
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) >= min_colours


def test_frames_are_pngs_of_the_requested_size(tmp_path, scene, line, gl):
    paths = render_frames(scene, line, tmp_path / "frames", n_frames=3, width=96, height=72)
    assert [p.name for p in paths] == ["frame_000.png", "frame_001.png", "frame_002.png"]
    images = []
    for p in paths:
        assert p.read_bytes()[:8] == PNG_SIGNATURE
        with Image.open(p) as im:
            assert im.format == "PNG" and im.size == (96, 72)
            assert_not_blank(im)
            images.append(np.asarray(im.convert("RGB")))
    assert not np.array_equal(images[0], images[-1])   # the arm moved
    # Again into the same folder with fewer frames: the earlier call's frames go, other files stay.
    (tmp_path / "frames" / "notes.txt").write_text("kept")
    again = render_frames(scene, line, tmp_path / "frames", n_frames=2, width=96, height=72, camera={})
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["frame_000.png", "frame_001.png", "notes.txt"]
    assert [p.name for p in again] == ["frame_000.png", "frame_001.png"]


def test_camera_mapping_changes_the_view(tmp_path, scene, line, gl):
    default = render_frames(scene, line[:1], tmp_path / "a", n_frames=1, width=64, height=48, camera={})[0]
    turned = render_frames(scene, line[:1], tmp_path / "b", n_frames=1, width=64, height=48,
                           camera={"azimuth": 0.0, "elevation": -60.0})[0]
    a, b = (np.asarray(Image.open(p).convert("RGB")) for p in (default, turned))
    assert not np.array_equal(a, b)


def test_animation_has_the_frame_count(tmp_path, scene, line, gl):
    path = render_animation(scene, line, tmp_path / "motion.gif", n_frames=5, width=64, height=48, fps=5, camera={})
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (64, 48)
        assert im.n_frames == 5
        im.seek(2)
        assert_not_blank(im, min_colours=8)


def test_unknown_camera_is_rejected_before_rendering(tmp_path, scene, line):
    with pytest.raises(cw.InputError, match="unknown camera 'nowhere'"):
        render_frames(scene, line, tmp_path, n_frames=1, width=32, height=24, camera="nowhere")
    with pytest.raises(cw.InputError, match="unknown camera keys"):
        render_frames(scene, line, tmp_path, n_frames=1, width=32, height=24, camera={"zoom": 2})
    for camera, message in [({"lookat": [0, 0]}, "'lookat' takes three numbers"),
                            ({"distance": "far"}, "'distance' takes a number"),
                            ({"azimuth": float("nan")}, "'azimuth' takes a number"),
                            ({"distance": -1.0}, "'distance' must be > 0")]:
        with pytest.raises(cw.InputError, match=message):
            render_frames(scene, line, tmp_path, n_frames=1, width=32, height=24, camera=camera)
    for fps in (True, 1e-4, 0, 200, "10"):
        with pytest.raises(cw.InputError, match="fps must be a number from 0.002 to 50"):
            render_animation(scene, line, tmp_path / "a.gif", n_frames=2, width=32, height=24, fps=fps)


def test_failed_backend_says_how_to_set_mujoco_gl(tmp_path, scene, line, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "no_such_backend")
    with pytest.raises(cw.CampError, match="MUJOCO_GL=no_such_backend.*MUJOCO_GL=egl"):
        render_frames(scene, line, tmp_path, n_frames=1, width=32, height=24)


def test_a_rendering_process_that_hangs_is_stopped_and_its_backend_given_up(monkeypatch):
    from camp_warp import gl

    monkeypatch.setattr(gl, "_JOB", "import time; time.sleep(60)")     # as a driver stuck making its context
    monkeypatch.setattr(gl, "_PROCESS_SECONDS", 1.0)
    monkeypatch.setattr(gl, "_PROCESS_SECONDS_PER_FRAME", 0.5)
    model = gl.mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
    view = {"lookat": [0, 0, 0], "distance": 1, "azimuth": 0, "elevation": 0}
    with pytest.raises(gl._NoContext, match="did not finish within 2 s and was stopped"):
        gl._render_elsewhere("osmesa", model, model.qpos0[None].repeat(2, 0), view, 8, 8)


def test_trace_plot_is_a_non_blank_png(tmp_path, scene, line):
    timed = save_trajectory(tmp_path / "line.npz", line, scene.robot, scene=scene)
    for name, trajectory in [("array.png", line), ("timed.png", timed)]:
        path = plot_traces(scene, trajectory, tmp_path / name, n_samples=60, width=400, height=320)
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        with Image.open(path) as im:
            assert im.size == (400, 320)
            assert_not_blank(im, min_colours=50)


def test_bad_trajectories_and_paths_are_refused_before_drawing(tmp_path, scene, line):
    """A Trajectory is checked as an array is (NaN, time stamps that do not increase or do not match), and a trace
    plot needs a file name whose suffix names its format: the file written is the one returned."""
    names = scene.robot.joint_names
    bad = line.copy()
    bad[3, 5] = np.nan
    for trajectory, message in [
            (cw.Trajectory(names, np.arange(30.0), bad), "non-finite"),
            (cw.Trajectory(names, np.arange(30.0)[::-1].copy(), line), "strictly increasing"),
            (cw.Trajectory(names, np.arange(29.0), line), "30 waypoints but time stamps of shape")]:
        with pytest.raises(cw.InputError, match=message):
            plot_traces(scene, trajectory, tmp_path / "t.png")
        with pytest.raises(cw.InputError, match=message):
            render_frames(scene, trajectory, tmp_path / "frames")
    (tmp_path / "folder").mkdir()
    for path in (tmp_path / "nosuffix", tmp_path / "t.xyz", tmp_path / "folder"):
        with pytest.raises(cw.InputError, match="named with its format's suffix"):
            plot_traces(scene, line, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]


@pytest.mark.parametrize("task, seed", [("wall_traversal", 0), ("ball_in_box_pregrasp", 3)])
def test_the_default_camera_frames_the_hand_in_every_frame(task, seed, gl):
    # MuJoCo's segmentation rendering of the frames' own view: the hand (palm and fingers) covers at least
    # MIN_HAND of every frame, the last one (the hand in the box, behind the wall) included, where the scene-wide
    # view shows it at under 1 %.
    sc = cached_scene(task, seed)
    line = np.linspace(sc.q_start, sc.q_goal, 20)
    framed = frame_coverage(sc, line, n_frames=6, width=240, height=180)
    assert framed.shape == (6,) and framed.min() >= MIN_HAND, framed
    wide = frame_coverage(sc, line, n_frames=6, width=240, height=180, camera={})
    assert wide.max() < 0.01, wide


def test_the_covers_are_drawn_over_the_robot(tmp_path, robot, gl):
    path = render_covers(robot, tmp_path / "covers.png", width=320, height=240)
    assert Image.open(path).size == (320, 240)
    assert_not_blank(Image.open(path))
    # MuJoCo's segmentation of the same view: most covers show, and over a good part of the picture.
    model = covers_model(robot, 320, 240)
    covers = np.array([model.geom(f"camp_cover_{c}").id for c in range(robot.ncapsule)])
    q = np.clip(robot.model.qpos0[robot.qpos_adr], robot.lower, robot.upper)
    qpos = _qpos(model, robot, q[None])
    seen = render_images(model, qpos, _default_view(model, robot, qpos, 320, 240), 320, 240, segment=True)[0, 0]
    shown = np.unique(seen[np.isin(seen, covers)])
    assert len(shown) >= robot.ncapsule // 2 and np.isin(seen, covers).mean() > 0.01
    with pytest.raises(cw.InputError, match="q takes 22 finite joint positions"):
        render_covers(robot, tmp_path / "bad.png", q=np.zeros(3))
