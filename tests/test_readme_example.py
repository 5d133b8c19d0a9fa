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
