"""`./run`: help installs nothing and exits 0; an unknown job is refused before anything is installed."""
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_help_and_unknown_jobs_install_nothing(tmp_path):
    shutil.copy(ROOT / "run", tmp_path / "run")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    helped = subprocess.run(["bash", "run", "help"], cwd=tmp_path, capture_output=True, text=True, timeout=30)
    assert helped.returncode == 0 and "./run tests" in helped.stdout
    unknown = subprocess.run(["bash", "run", "fly"], cwd=tmp_path, capture_output=True, text=True, timeout=30)
    assert unknown.returncode == 2 and "unknown job 'fly'" in unknown.stderr
    assert not (tmp_path / ".venv").exists()
