"""`make demo`: the main job, end to end on the virtual rig, with defaults.

1. a scan and a probe session on the `blocks` terrain (`--rig virtual`: the in-process simulation, sim mode,
   lock-step; everything logged to MCAP);
2. offline labels from the raw streams, the DEM from the depth frames (with its error against the
   simulated ground truth), the near-to-far prediction with its cluster sweep, and every other predictor
   (knn, physics, hybrid, oracle) on the same split, one map each;
3. the whole session replayed into a rerun recording, with the prediction;
4. the incline experiment of Fig. 6 with a few cycles per angle, and the paper's Tables I/II and Fig. 5 on the
   synthetic footholds, in the paper's reading and in the robust one;
5. meanwhile, in a second process (this machine has two cores): the exploration strategies' learning curves on
   `natural` (a small `footprobe explore --compare`, about as long as the rest).

Everything lands in one report folder with a README.md that has the tables and figures.
"""

from __future__ import annotations

import json
import multiprocessing
import signal
import time
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path

from contract.viewer import die_with_parent
from rig.config import RigConfig, SimConfig

FRICTION = 0.8


def run_demo(out: str | Path, footholds: str = "grid:10x10", incline_cycles: int = 2, force: bool = False) -> int:
    """The demo into the folder `out`; an earlier demo's files there are replaced only with `force`."""
    from analysis.info import format_info, log_info
    from contract.output import OutputError, write_text
    from rig.experiment import format_summary, parse_footholds, probe_session

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file; the demo writes a folder")
    earlier = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if earlier and not force:
        listed = ", ".join(earlier[:4]) + (", ..." if len(earlier) > 4 else "")
        raise OutputError(f"{out} holds an earlier demo ({listed}); pass --force to replace it (`make demo` does), "
                          "or choose another --out")
    grid = parse_footholds(footholds)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # the second process dies with this one (SIGKILL too), and a Ctrl-C or an error here stops it at once: its log
    # closes as SIGTERM unwinds it (a process pool's exit waited for it to finish the incline; its terminate() could
    # hang on a worker stopped mid-task, so it is one plain process and a pipe)
    ctx = multiprocessing.get_context("spawn")
    receive, send = ctx.Pipe(duplex=False)
    side = ctx.Process(target=_side_process, args=(send, str(out), force), name="demo-side")
    side.start()
    send.close()
    try:
        print(f"== probe session on `blocks`: {len(grid)} footholds (virtual rig: sim mode, lock-step); the "
              "exploration strategies run in a second process", flush=True)
        log = out / "blocks.mcap"
        summary, _ = probe_session(RigConfig(sim=SimConfig(terrain="blocks", friction=FRICTION)), grid, log,
                                   scan_frames=10, force=force)
        print(format_summary(summary))
        info = log_info(log)
        print(format_info(info))
        report = ["# footprobe demo", "", f"Virtual rig, simulated friction {FRICTION}. Every file named here is in "
                  "this folder.", "", "## Probe session on blocks", "", "```", format_summary(summary), "```", ""]
        report += analyse_session(log, out, force)
        report += incline_report(out, incline_cycles, force) + study_report(out, force)
        print("== waiting for the exploration strategies", flush=True)
        report += _side_result(receive, side)
    except BaseException:
        _stop(side)
        raise
    finally:
        receive.close()
        side.join()
    write_text(out / "info.json", json.dumps(info, indent=2), force=force)
    write_text(out / "README.md", "\n".join(report) + "\n", force=force)
    files = sorted(p.name for p in out.iterdir() if p.is_file())
    print(f"\ndone in {time.perf_counter() - t0:.0f} s: {out}/README.md\n  " + ", ".join(files))
    print(f"  open the recording with: .venv/bin/footprobe replay {log}  (or .venv/bin/rerun {out / 'blocks.rrd'})")
    return 0


def _side_process(send: Connection, out: str, force: bool) -> None:
    """The second process: `explore_report`, its report's lines (or its error) back through the pipe. It is killed
    outright when the demo dies (it runs simulated sessions only: nothing to disable, and its log stays recoverable);
    a demo that is only stopped first asks it with SIGTERM (`_stop`), which closes its logs."""
    die_with_parent(signal.SIGKILL)
    try:
        send.send(("lines", explore_report(Path(out), force)))
    except Exception as exc:
        send.send(("error", exc))


def _side_result(receive: Connection, side: BaseProcess) -> list[str]:
    try:
        kind, value = receive.recv()
    except EOFError:  # it died without a word (killed)
        side.join()
        raise RuntimeError(f"the demo's second process (exploration) died: exit {side.exitcode}") from None
    if kind == "error":
        raise value
    return list(value)


SIDE_STOP_S = 30.0  # SIGTERM closes its logs as it unwinds; one that has not ended by then is killed


def _stop(side: BaseProcess) -> None:
    if side.is_alive():
        side.terminate()
        side.join(SIDE_STOP_S)
    if side.is_alive():
        side.kill()


def analyse_session(log: Path, out: Path, force: bool = False) -> list[str]:
    """Labels, DEM, prediction and the rerun recording of one session; the report's lines."""
    from analysis.dem import dem_report
    from analysis.labels import format_labels, label_log, write_labels
    from analysis.predict import prediction_figure, run
    from analysis.prediction import PredictParams, format_prediction
    from analysis.replay import replay

    print("== offline labels", flush=True)
    labels, lsum = label_log(log)
    write_labels(labels, out / "labels.parquet", [log], force)
    print(format_labels(lsum))
    print("== DEM from the depth frames", flush=True)
    dem = dem_report(log, out / "dem.npz", png=True, force=force)
    e = dem.get("error", {})
    dem_line = (f"DEM {dem['dem']['shape'][1]} x {dem['dem']['shape'][0]} cells of 1 mm from {dem['dem']['frames']} "
                f"frames; against the ground truth after ICP: RMSE {1e3 * e.get('rmse_m', float('nan')):.2f} mm, "
                f"p95 {1e3 * e.get('p95_abs_error_m', float('nan')):.2f} mm, probed area covered "
                f"{100 * e.get('coverage_probed', float('nan')):.1f}%")
    print(dem_line)
    print("== near-to-far prediction (K-means on F2 of the surface the foot meets, k by Dunn's index, "
          "half of the probes label the clusters), and every other model on the same split", flush=True)
    prediction, probes = run([log], log, PredictParams(models=("all",)))
    prediction.save(out / "prediction.npz", [log], force)
    prediction_figure(prediction, out / "prediction.png", probes, force)
    text = format_prediction(prediction)
    print(text)
    print("== rerun recording", flush=True)
    rrd = replay(log, save=out / "blocks.rrd", prediction=out / "prediction.npz", force=force)
    print(f"rerun recording -> {rrd}")
    return ["## Offline labels", "", "```", format_labels(lsum), "```", "", "`labels.parquet`", "",
            "## DEM", "", dem_line, "", "![DEM](dem.png)", "",
            "## Near-to-far prediction", "", "```", text, "```", "", "![prediction](prediction.png)", "",
            "`prediction.npz`, and the session in rerun: `blocks.rrd`", ""]


def incline_report(folder: Path, cycles: int, force: bool = False) -> list[str]:
    """The incline experiment (Fig. 6); the report's lines."""
    from rig.experiment import incline_experiment

    print("== incline experiment (Fig. 6)", flush=True)
    incline = incline_experiment(RigConfig(sim=SimConfig(friction=FRICTION)), [0, 10, 20, 30, 40], cycles,
                                 folder / "incline.mcap", progress=False, force=force)
    rows = ["| angle | cycles | mu_F median | mu median | ideal mu_F | outcomes |",
            "| --- | --- | --- | --- | --- | --- |"]
    for a in incline["angles"]:
        rows.append(f"| {a['angle_deg']:g} | {a['cycles']} | {_num(a['mu_f_median'])} | {_num(a['mu_median'])} | "
                    f"{a['expected_mu_f']:.3f} | {a['outcomes']} |")
    print("\n".join(rows), flush=True)
    return ["## Incline experiment (simulated mu = 0.8)", "", *rows, "", f"![box plot]({Path(incline['plot']).name})",
            ""]


def study_report(folder: Path, force: bool = False) -> list[str]:
    """The paper's Tables I/II and Fig. 5 on the synthetic footholds, in both readings; the report's lines."""
    from analysis.study import shape_recovery, silhouette_figures, synthetic_study
    from analysis.tables import format_sweep

    lines = ["## Synthetic footholds", ""]
    for reading in ("paper", "robust"):
        sweeps = synthetic_study("F2", ("kmeans", "fcm"), reading=reading)
        tables = "\n\n".join(format_sweep(sw, f"{name}: {sw.method} on the synthetic footholds, F2, {reading} reading")
                              for name, sw in zip(("Table I", "Table II"), sweeps, strict=True))
        ari = shape_recovery(reading)
        ari_line = ("Fig. 5, adjusted Rand index of K-means k = 6 against the true shapes: "
                    + ", ".join(f"{fs} {v:.2f}" for fs, v in ari.items()))
        figures = silhouette_figures(folder, reading=reading, force=force)
        print(f"== synthetic footholds, {reading} reading: Tables I/II and Fig. 5\n{tables}\n{ari_line}", flush=True)
        lines += [f"### The {reading} reading", "", READING_TEXT[reading], "", "```", tables, "```", "", ari_line, "",
                  *[f"![{f.stem}]({f.name})" for f in figures], ""]
    return lines


EXPLORE_BUDGET, EXPLORE_GRID, EXPLORE_HOLDOUT = 20, 36, 6


def explore_report(folder: Path, force: bool = False) -> list[str]:
    """Every exploration strategy on `natural` with a small budget (the grid with 6 x 6), scored against the
    ground-truth map and on 6 x 6 held-out probes; the report's lines."""
    from analysis.candidates import ExploreParams
    from footprobe.explore import compare, format_compare

    params = ExploreParams(budget=EXPLORE_BUDGET, holdout=EXPLORE_HOLDOUT)
    result = compare(RigConfig(sim=SimConfig(terrain="natural", friction=FRICTION)), params, folder / "explore.mcap",
                     grid_budget=EXPLORE_GRID, progress=False, force=force)
    text = format_compare(result)
    print(f"== active exploration on natural (footprobe explore --compare)\n{text}", flush=True)
    return ["## Active exploration on natural", "",
            f"`footprobe explore --compare --terrain natural --budget {EXPLORE_BUDGET} --grid-budget {EXPLORE_GRID} "
            f"--holdout {EXPLORE_HOLDOUT}`: each strategy chooses its footholds from the scan's DEM and refits the "
            f"{params.model} model after every probe (the physics or the forward model, whichever cross-validates "
            "better on the labels so far). The MAE is against the ground-truth map (the forward oracle: what the "
            "probe reads with the simulated friction where the simulated ball rests) and on the held-out probed "
            "footholds. One log per strategy (`explore-<strategy>.mcap`).", "", "```", text, "```", "",
            f"![learning curves]({Path(result['plot']).name})", ""]


READING_TEXT = {
    "paper": "Rotations by multiples of 90° and F2's moments of the raw heights, 50 mm above a base (the paper's "
             "μpq of h itself): DI, S, XB, PC and CE pick the six shapes, as in the paper.",
    "robust": "Arbitrary rotations and F2's moments of h - min per sub-region (footprobe's default for real "
              "terrain): the square patch's corners and the mass of a flat noisy patch blur the six shapes.",
}


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"
