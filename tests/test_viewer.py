"""The plan viewer (camp_warp/viewer.py, `camp-warp view`) in a real headless browser: Debian's Chromium, driven by
Playwright (.ci/run installs Chromium before the tests)."""

import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import cached_scene

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no Chromium on this machine (.ci/run installs Debian's)")
W, H = 900, 700


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pixel(camera: dict, p: np.ndarray) -> tuple[int, int]:
    """Where a world point lands in the W x H page: the pinhole camera the viewer sets (three.js's: vertical field
    of view, +z up)."""
    pos, at = np.asarray(camera["position"], float), np.asarray(camera["look_at"], float)
    f = (at - pos) / np.linalg.norm(at - pos)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = p - pos
    t = np.tan(camera["fov"] / 2)
    x = (d @ r) / ((d @ f) * t * W / H)
    y = (d @ u) / ((d @ f) * t)
    return int(round((x + 1) / 2 * W)), int(round((1 - y) / 2 * H))


def _browser(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--use-angle=swiftshader",
                                                                      "--enable-unsafe-swiftshader"])


def test_the_page_draws_the_plan_and_the_slider_moves_the_hand():
    from PIL import Image
    from playwright.sync_api import sync_playwright

    from camp_warp.viewer import PlanViewer

    scene = cached_scene("ball_in_box_pregrasp", 3)
    q = np.linspace(scene.q_start, scene.q_goal, 30)
    viewer = PlanViewer(scene, q, port=_free_port())
    try:
        with sync_playwright() as p:
            browser = _browser(p)
            page = browser.new_page(viewport={"width": W, "height": H})
            errors = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"http://127.0.0.1:{viewer.server.get_port()}")
            page.wait_for_selector("canvas", timeout=30000)
            page.wait_for_timeout(4000)
            first = np.asarray(Image.open(__import__("io").BytesIO(page.screenshot())).convert("RGB"), int)
            viewer.slider.value = len(q) - 1            # as a user dragging it: the server moves the robot
            page.wait_for_timeout(2500)
            last = np.asarray(Image.open(__import__("io").BytesIO(page.screenshot())).convert("RGB"), int)
            browser.close()
    finally:
        viewer.stop()
    assert not errors, errors
    # Not blank: the scene covers a good part of the page, in more than the background's colour.
    background = np.median(first.reshape(-1, 3), axis=0)
    assert (np.abs(first - background).sum(axis=2) > 60).mean() > 0.05
    # At the palm's projected position at waypoint 0 the pixels change when the slider goes to the last waypoint.
    x, y = _pixel(viewer.camera, viewer.palm(0))
    assert 0 <= x < W and 0 <= y < H
    window = (slice(max(y - 12, 0), y + 12), slice(max(x - 12, 0), x + 12))
    assert np.abs(first[window] - last[window]).sum(axis=2).mean() > 30
    # Elsewhere far from both palm positions (the top-left corner) nothing moves.
    assert np.abs(first[:20, 400:500] - last[:20, 400:500]).max() == 0


def test_the_view_command_serves_until_interrupted(tmp_path):
    import camp_warp as cw

    scene = cached_scene("wall_traversal", 10)
    path = tmp_path / "line.npz"
    cw.save_trajectory(path, np.linspace(scene.q_start, scene.q_goal, 5), scene.robot, scene=scene)
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "camp_warp.cli", "view", str(path), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        while not lines or not lines[-1].startswith("viewing"):   # viser's own banner comes first
            lines.append(proc.stdout.readline())
            assert lines[-1] or proc.poll() is None, (lines, proc.stderr.read())
        assert f"http://127.0.0.1:{port}" in lines[-1], lines
        deadline = time.time() + 30
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        else:
            pytest.fail("the viewer never listened")
    finally:
        proc.send_signal(2)
        assert proc.wait(timeout=30) == 130
