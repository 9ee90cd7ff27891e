"""The analysis fanned out over a campaign folder's finished sessions, on the campaign's engine: a DEM or labels
file per log, and the prediction trained on them. Every output is checked before any worker starts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from footprobe.campaign import MANIFEST, read_manifest
from footprobe.engine import engine

if TYPE_CHECKING:
    from analysis.prediction import Prediction, PredictParams


def predict_campaigns(train: Sequence[str | Path], target: str | Path, params: PredictParams, output: str | Path,
                      png: str | Path | None = None, force: bool = False, workers: int | None = None,
                      scheduler: str | None = None) -> tuple[Prediction, Path, Path]:
    """`footprobe predict` where a training entry may be a campaign folder: its finished sessions train, and
    their footholds are computed on the campaign's engine (Dask); plain logs are read in this process."""
    from analysis.predict import predict_to_files

    logs = [log for t in train for log in (campaign_logs(Path(t)) if Path(t).is_dir() else [Path(t)])]
    if not any(Path(t).is_dir() for t in train):
        return predict_to_files(logs, target, params, output, png, force)
    with engine(workers, scheduler) as client:
        return predict_to_files(logs, target, params, output, png, force,
                                mapper=lambda f, xs: client.gather(client.map(f, xs, pure=False)))


def campaign_logs(folder: Path) -> list[Path]:
    """The finished sessions' logs of a campaign folder, in manifest order."""
    rows = read_manifest(folder)
    if not rows:
        raise ValueError(f"{folder} has no {MANIFEST}: not a campaign folder")
    # the log beside its manifest (manifests before footprobe stored paths relative to where they ran)
    return [folder / Path(r["log"]).name for r in rows if r["status"] == "done"]


# -- the analysis, fanned out over a campaign's logs ---------------------------------------------------------
def fan_out(task: Callable[[Path], Any], logs: list[Path], workers: int | None = None,
            scheduler: str | None = None) -> list[Any]:
    """`task` on every log, on the campaign's engine; results in the order of `logs`."""
    if not logs:
        return []
    with engine(workers, scheduler) as client:
        return client.gather(client.map(task, logs, pure=False))


def label_one(log: Path, out_dir: Path, tolerance: float, force: bool) -> dict:
    """`footprobe label LOG -o OUT_DIR/LOG.parquet`, in a worker."""
    from analysis.labels import label_log, write_labels

    labels, summary = label_log(log, mu_tolerance=tolerance)
    summary["output"] = str(write_labels(labels, out_dir / f"{log.stem}.parquet", [log], force))
    return summary


def dem_one(log: Path, out_dir: Path, params: Any, png: bool, force: bool) -> dict:
    """`footprobe dem LOG -o OUT_DIR/LOG.npz`, in a worker."""
    from analysis.dem import dem_report

    return dem_report(log, out_dir / f"{log.stem}.npz", params, png=png, force=force)


def per_log_outputs(logs: list[Path], out_dir: Path, suffix: str, force: bool) -> None:
    """Every output of a fan-out checked before any worker starts (the output policy, for a folder)."""
    from contract.output import check_output

    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir} is a file; a campaign's outputs go into a folder")
    for log in logs:
        check_output(out_dir / f"{log.stem}{suffix}", [log], force)


def dem_campaign(folder: Path, output: str | None, params: Any, png: bool, force: bool, workers: int | None = None,
                 scheduler: str | None = None) -> list[dict]:
    """`footprobe dem FOLDER`: a DEM per finished session, into `output` (default FOLDER/dem)."""
    logs, out = campaign_logs(folder), Path(output or folder / "dem")
    per_log_outputs(logs, out, ".npz", force)
    return fan_out(partial(dem_one, out_dir=out, params=params, png=png, force=force), logs, workers, scheduler)


def label_campaign(folder: Path, output: str | None, tolerance: float, force: bool, workers: int | None = None,
                   scheduler: str | None = None) -> list[dict]:
    """`footprobe label FOLDER`: a labels file per finished session, into `output` (default FOLDER/labels)."""
    logs, out = campaign_logs(folder), Path(output or folder / "labels")
    per_log_outputs(logs, out, ".parquet", force)
    return fan_out(partial(label_one, out_dir=out, tolerance=tolerance, force=force), logs, workers, scheduler)
