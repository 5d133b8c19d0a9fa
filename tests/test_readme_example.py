"""The README's own-robot example, run as written: the Menagerie UR5e + Allegro pair through a scene file."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import camp_warp as cw
from conftest import MENAGERIE

README = Path(__file__).resolve().parents[1] / "README.md"


def _block(marker: str, language: str) -> str:
    text = README.read_text()
    m = re.search(rf"<!-- {marker} -->\s*```{language}\n(.*?)```", text, re.S)
    assert m, f"README has no {language} block after <!-- {marker} -->"
    return m.group(1)


def test_readme_blocks_exist():
    assert "cw.load_scene" in _block("own-robot script", "python")
    assert "[robot]" in _block("own-robot scene", "toml")


def test_own_robot_example_plans_and_validates(tmp_path):
    if not MENAGERIE.is_dir():
        pytest.skip("../shared/robots/menagerie is absent")
    for name in ("ur5e.xml", "allegro_right.xml"):
        shutil.copy(MENAGERIE / name, tmp_path / name)
    (tmp_path / "scene.toml").write_text(_block("own-robot scene", "toml"))
    (tmp_path / "example.py").write_text(_block("own-robot script", "python"))
    out = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split("\n")
    assert lines[0].startswith("planned: True"), out.stdout
    assert lines[1].startswith("exact check: True"), out.stdout
    traj = cw.load_trajectory(tmp_path / "menagerie_reach.json")
    assert traj.positions.shape[1] == 22 and traj.joint_names[6] == "hand/ffj0"


def test_own_robot_script_adds_the_mount_site_that_menagerie_lacks(tmp_path):
    """Menagerie's UR5e has no hand_mount site: the script adds it where the test copy has it, so that the hand sits
    on the arm as it does in the example that plans."""
    import mujoco
    import numpy as np

    if not MENAGERIE.is_dir():
        pytest.skip("../shared/robots/menagerie is absent")
    script = _block("own-robot script", "python")
    models = []
    for name, drop_site in (("kept", False), ("added", True)):
        d = tmp_path / name
        d.mkdir()
        shutil.copy(MENAGERIE / "allegro_right.xml", d / "allegro_right.xml")
        text = (MENAGERIE / "ur5e.xml").read_text()
        if drop_site:
            text, n = re.subn(r'\s*<site name="hand_mount"[^>]*/>', "", text)
            assert n == 1
        (d / "ur5e.xml").write_text(text)
        (d / "example.py").write_text(script)
        # The script's module level writes the MJCF; its main block (the plan) does not run under another name.
        subprocess.run([sys.executable, "-c", "import runpy; runpy.run_path('example.py', run_name='readme')"],
                       cwd=d, check=True, capture_output=True, timeout=300)
        model = mujoco.MjModel.from_xml_path(str(d / "ur5e_allegro.xml"))
        data = mujoco.MjData(model)
        data.qpos[:] = np.random.default_rng(0).uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        mujoco.mj_kinematics(model, data)
        models.append((model, data))
    (a, da), (b, db) = models
    assert a.ngeom == b.ngeom and a.njnt == b.njnt == 22
    np.testing.assert_allclose(db.geom_xpos, da.geom_xpos, atol=1e-12)
    np.testing.assert_allclose(db.geom_xmat, da.geom_xmat, atol=1e-12)
