"""occbench's ``hydra/sweeper=ablation``: runs the rows × seeds of ablation tables (see ``occbench.sweep``).

Hydra only accepts plugins from the ``hydra_plugins`` namespace package, so the sweeper lives here; the
planning and bookkeeping it relies on live in ``occbench.ablation`` and ``occbench.sweep``.
"""


import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobStatus
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig

from occbench.ablation import ABLATIONS_DIR, Job, load_tables, plan, substitute_checkpoints
from occbench.errors import OccbenchError
from occbench.sweep import finished_checkpoint, job_dir
from occbench.utils import atomic_write_json, config_hash, read_json

log = logging.getLogger("occbench.sweep")


@dataclass
class AblationSweeperConf:
    _target_: str = "hydra_plugins.occbench_sweeper.ablation_sweeper.AblationSweeper"
    tables: str = "all"
    seeds: str = "0"
    scale: str = "smoke"
    results_dir: str = "results"
    ablations_dir: str = str(ABLATIONS_DIR)


ConfigStore.instance().store(group="hydra/sweeper", name="ablation", node=AblationSweeperConf, provider="occbench")


class AblationSweeper(Sweeper):
    """Hydra sweeper over the rows of ablation tables (see the module docstring)."""

    def __init__(self, tables: str, seeds: str, scale: str, results_dir: str, ablations_dir: str) -> None:
        super().__init__()
        self.tables, self.scale = str(tables), str(scale)
        self.seeds = [int(s) for s in str(seeds).split(",") if s.strip()]
        self.results = Path(results_dir).resolve()
        self.ablations_dir = Path(ablations_dir)
        self.config: DictConfig | None = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        from hydra.core.plugins import Plugins

        self.config, self.hydra_context = config, hydra_context
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config)

    def _compose(self, job: Job, overrides: list[str]) -> DictConfig:
        try:
            return self.hydra_context.config_loader.load_sweep_config(self.config, overrides)
        except Exception as error:
            raise OccbenchError(f"ablations/{job.table}.yaml: row {job.row!r}: {error}") from None

    def sweep(self, arguments: list[str]) -> Any:
        layers = plan(load_tables(self.tables, self.ablations_dir), self.scale, self.seeds, arguments,
                      self.ablations_dir)
        checkpoints: dict[tuple[str, int], str] = {}
        status: dict[str, dict] = {}
        runs: dict[str, Path] = {}  # config hash → the directory that computes it in this sweep
        job_idx = 0
        # This sweep's status, rewritten after every layer so that an interrupted sweep still says what it did.
        summary = self.results / self.scale / "sweep_status.json"
        atomic_write_json(summary, status)
        for layer in layers:
            launch: list[tuple[Job, Path, list[str]]] = []
            twins: list[tuple[Job, Path, Path]] = []
            for job in layer:
                name = f"{job.key}/seed{job.seed}"
                try:
                    overrides = list(substitute_checkpoints(job, checkpoints))
                    digest = config_hash(self._compose(job, overrides))
                except OccbenchError as error:  # a bad row must not stop the other rows
                    status[name] = {"status": "failed", "error": str(error)}
                    log.error("%s: %s", name, error)
                    continue
                run_dir = job_dir(self.results, self.scale, job, digest)
                if digest in runs and runs[digest] != run_dir:
                    # Rows of different tables that compute the same config share one run.
                    twins.append((job, run_dir, runs[digest]))
                    continue
                runs[digest] = run_dir
                done = finished_checkpoint(run_dir, digest)
                if done is not None:
                    checkpoints[(job.key, job.seed)] = done
                    status[name] = {"status": "skipped", "dir": str(run_dir)}
                    log.info("%s: finished earlier, skipped (%s)", name, run_dir)
                    continue
                launch.append((job, run_dir, [
                    *overrides, "resume=true", f"hydra.sweep.dir={run_dir.parent}",
                    f"hydra.sweep.subdir={run_dir.name}"]))
            if launch:
                returns = self.launcher.launch([o for _, _, o in launch], initial_job_idx=job_idx)
                job_idx += len(launch)
                for (job, run_dir, _), ret in zip(launch, returns, strict=True):
                    status[f"{job.key}/seed{job.seed}"] = self._record(job, run_dir, ret, checkpoints)
            for job, run_dir, twin in twins:
                status[f"{job.key}/seed{job.seed}"] = self._link(job, run_dir, twin, checkpoints)
            atomic_write_json(summary, status)
        states = ("completed", "skipped", "shared", "failed")
        counts = {s: sum(v["status"] == s for v in status.values()) for s in states}
        log.info("sweep finished: %s (details in %s)", counts, summary)
        return status

    @staticmethod
    def _record(job: Job, run_dir: Path, ret, checkpoints: dict) -> dict:
        if ret.status == JobStatus.COMPLETED:
            digest = read_json(run_dir / "metrics.json")["config_hash"]
            checkpoints[(job.key, job.seed)] = finished_checkpoint(run_dir, digest)
            return {"status": "completed", "dir": str(run_dir)}
        error = ret._return_value
        log.error("%s/seed%d failed: %s: %s", job.key, job.seed, type(error).__name__, error)
        return {"status": "failed", "dir": str(run_dir), "error": f"{type(error).__name__}: {error}"}

    @staticmethod
    def _link(job: Job, run_dir: Path, twin: Path, checkpoints: dict) -> dict:
        metrics = twin / "metrics.json"
        if not metrics.is_file():
            return {"status": "failed", "dir": str(run_dir), "error": f"the identical run {twin} did not finish"}
        if not run_dir.exists():
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            run_dir.symlink_to(twin, target_is_directory=True)
        checkpoints[(job.key, job.seed)] = finished_checkpoint(twin, read_json(metrics)["config_hash"])
        return {"status": "shared", "dir": str(run_dir), "same_as": str(twin)}
