"""tools/env_identity.py: the check that holds an env speed-up to the same trajectories, bit for bit.
A copy of this checkout's code is equal to it; the same copy with the LiDAR's scale off by one part
in a million differs, from the first observation on."""

from __future__ import annotations

import pathlib
import shutil

from book_fixtures import load_tool

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCALE_LINE = "scale = self.lidar.range_max if self.depth is None else DEPTH_MAX"  # the observation's range scale


def test_env_identity_sees_equal_trees_and_a_one_ppm_change(tmp_path, capsys):
    tool = load_tool("env_identity")
    reference = tmp_path / "reference"
    shutil.copytree(ROOT / "trustnav_core", reference / "trustnav_core", ignore=shutil.ignore_patterns("__pycache__"))
    assert tool.main([str(reference), "--steps", "30"]) == 0
    assert capsys.readouterr().out.count(" equal ") == len(tool.CONFIGS)
    env_file = reference / "trustnav_core" / "world" / "env.py"
    source = env_file.read_text()
    assert SCALE_LINE in source, "the env's observation scale moved: update this test"
    env_file.write_text(source.replace(SCALE_LINE, SCALE_LINE.replace("range_max if", "range_max * (1 + 1e-6) if")))
    assert tool.main([str(reference), "--steps", "30"]) == 1
    out = capsys.readouterr().out
    assert "circuit                    DIFFERS from record 0" in out, out
