import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_ships_configs_and_descriptions(tmp_path):
    """An installed (not editable) package must find configs/ and the LEAP URDF."""
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)],
        check=True, capture_output=True, cwd=tmp_path,
    )
    (wheel,) = tmp_path.glob("tro_deploy-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ("configs/robots/xarm7.yaml", "configs/robots/leap.yaml", "configs/robots/allegro.yaml",
                     "planner/robots/descriptions/leap_hand_right.urdf", "deploy/cli.py"):
        assert required in names, required
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "deploy = deploy.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()
