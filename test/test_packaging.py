"""A wheel holds every shipped weight and config file, and a prefit runs from a non-editable install."""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vistracker_ros"


def _run(cmd: list, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kwargs)
    assert done.returncode == 0, f"{' '.join(map(str, cmd))} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}"
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # Without build isolation where setuptools is here: nothing is downloaded to build.
    isolation = [] if importlib.util.find_spec("setuptools") is None else ["--no-build-isolation"]
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", *isolation, "-w", out, ROOT],
         cwd=tmp_path_factory.getbasetemp())
    (whl,) = out.glob("vistracker_ros-*.whl")
    return whl


@pytest.mark.slow
def test_the_wheel_holds_every_shipped_weight_and_config_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    weights = [p.relative_to(ROOT).as_posix() for p in PACKAGE.glob("*/data/*") if p.is_file()]
    assert len(weights) >= 5
    assert not [w for w in weights if w not in names]
    data = f"vistracker_ros-0.1.0.data/data/share/vistracker_ros"
    for cfg in (ROOT / "config").iterdir():
        assert f"{data}/config/{cfg.name}" in names
    assert f"{data}/package.xml" in names


@pytest.mark.slow
def test_a_prefit_runs_from_the_wheel_installed_in_a_scratch_environment(wheel, tmp_path):
    # A scratch environment with the wheel installed; its dependencies come from this one's
    # site-packages by a plain path (.pth), which does not load this environment's editable finder.
    scratch = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", scratch])
    python = scratch / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps", "--no-index", wheel])
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    (site / "zz_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}

    where = _run([python, "-c", "import vistracker_ros.config as c; print(c.__file__); print(c.config_dir())"],
                 cwd=tmp_path, env=env).stdout.split()
    assert Path(where[0]).is_relative_to(site), where
    assert Path(where[1]) == scratch / "share" / "vistracker_ros" / "config"

    vistracker = scratch / "bin" / "vistracker"
    _run([vistracker, "data", "synth", "--out", tmp_path / "seqs", "--sequences", "1", "--frames", "20",
          "--objects", "boxmedium", "--size", "320x240", "--workers", "1"], cwd=tmp_path, env=env)
    (seq,) = [p for p in (tmp_path / "seqs").iterdir() if (p / "info.json").is_file()]
    done = _run([vistracker, "prefit", "--seq", seq, "--out", tmp_path / "fit.json", "--windowed"],
                cwd=tmp_path, env=env)
    frames = json.loads((tmp_path / "fit.json").read_text())["frames"]
    assert len(frames) == 20, done.stdout
