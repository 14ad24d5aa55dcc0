"""A wheel install carries its configs: ``pip install .`` into a fresh venv runs ``occbench-train``."""

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_non_editable_install_trains_from_its_packaged_configs(tmp_path):
    source = tmp_path / "source"  # a copy: building in place would leave build/ and egg-info in the checkout
    shutil.copytree(REPO / "src", source / "src", ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = Path(sysconfig.get_path("purelib", vars={"base": str(venv), "platbase": str(venv)}))
    # The dependencies (torch, lightning, setuptools to build, ...) come from this environment, after the
    # venv's own packages; only the package under test is installed there, without an editable finder.
    packages = [p for p in sys.path if Path(p).name == "site-packages"]  # not the checkout's src/
    (site / "zz_test_dependencies.pth").write_text("\n".join(packages) + "\n")
    pip = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "--quiet",
           "--no-deps", "--no-build-isolation"]
    built = subprocess.run([*pip, str(source)], capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr[-3000:]
    shutil.rmtree(source)  # nothing may be read from the source tree

    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ""}
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import occbench; print(occbench.__file__)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True).stdout
    assert where.startswith(str(site)), where
    run = subprocess.run([str(venv / "bin" / "occbench-train"), "exp=vishall3d", "trainer=debug",
                          f"hydra.run.dir={work / 'run'}", f"paths.cache_dir={work / 'cache'}"],
                         cwd=work, env=env, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (work / "run" / "config.yaml").is_file()
