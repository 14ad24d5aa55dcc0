"""End to end: one training step of the papers' experiments on the tiny real-format fixtures (slow)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fixtures_real import occ3d_overrides, sk_overrides, write_nuscenes, write_semantickitti

REPO = Path(__file__).resolve().parents[1]


def run_train(args: list[str], tmp_path: Path, env_path: str | None = None) -> subprocess.CompletedProcess:
    import os

    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    if env_path:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (env_path, env.get("PYTHONPATH")) if p)
    command = [sys.executable, "-m", "occbench.train", *args, "trainer=debug", "logger=csv",
               f"hydra.run.dir={tmp_path / 'run'}"]
    return subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=1200)


@pytest.mark.slow
def test_vishall3d_on_semantickitti(tmp_path: Path) -> None:
    root = tmp_path / "semantickitti"
    write_semantickitti(root)
    result = run_train(["exp=vishall3d", "data=semantickitti", *sk_overrides(root), "data.label_scale=4",
                        "data.image_size=[96,320]"], tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (tmp_path / "run" / "metrics.json").is_file()


@pytest.mark.slow
def test_warp_lidar_on_occ3d(tmp_path: Path) -> None:
    pytest.importorskip("nuscenes")
    import nuscenes

    root = tmp_path / "nuscenes"
    write_nuscenes(root)
    site = str(Path(nuscenes.__file__).resolve().parents[1])
    result = run_train(["exp=warp_lidar", "data=occ3d_nuscenes", *occ3d_overrides(root), "data.image_size=[96,160]"],
                       tmp_path, env_path=site)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (tmp_path / "run" / "metrics.json").is_file()
