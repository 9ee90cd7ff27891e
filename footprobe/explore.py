"""`footprobe explore`: scan, then probe one chosen foothold at a time and refit, into one log.

The choosing is :mod:`analysis.exploration`; this module runs it on a rig (any mode) and logs every choice
(`/explore/choices`, with its strategy and score) and every refit (`/explore/progress`, the learning
curve) beside the probes' own streams. `compare` runs the strategies on the same terrain and seed and
draws their learning curves.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from google.protobuf.timestamp_pb2 import Timestamp
from tqdm import tqdm

from analysis.candidates import Candidates, ExploreParams, candidate_set, check_candidates, describe, holdout_points
from analysis.choices import STRATEGIES
from analysis.dem import Dem, DemParams, dem_from_frames
from analysis.exploration import CurvePoint, Explorer, curve_json
from analysis.footholds import Footholds, sim_truth
from analysis.strategies import Choice, NoCandidateError
from contract.output import check_output, save_figure
from contract.pinhole import depth_metres
from contract.probemaths import LABELLED, ProbeProtocol
from contract.urdf import CAMERA_FRAME
from logformat.messages.explore_pb2 import ExploreChoice, ExploreProgress
from logformat.reader import DepthFrame
from logformat.writer import Recorder
from rig.camera.base import DepthObservation
from rig.config import RigConfig
from rig.experiment import check_outputs, check_session_length, prepare, session_log
from rig.probe import Prober, ProbeResult
from rig.rig import Rig

log = logging.getLogger(__name__)


@dataclass
class ExploreResult:
    """What one exploration did: its choices, its learning curve and its timing."""

    strategy: str
    model: str
    curve: list[dict]
    choices: list[dict]
    stop_reason: str
    mae_kind: str
    probe_rig_s: list[float]
    probe_wall_s: list[float]
    decision_s: list[float]
    log: str
    holdout: tuple[np.ndarray, np.ndarray] | None = None  # (xy, mu_F) of the held-out footholds

    def as_dict(self) -> dict:
        # the first choice comes before any probe and holds the strategy's one-time setup (K-means, a KD-tree):
        # it is reported apart, the rest are the pauses between probes
        first = self.decision_s[0] if self.decision_s else 0.0
        decision = np.array(self.decision_s[1:]) if len(self.decision_s) > 1 else np.zeros(1)
        rig = float(np.mean(self.probe_rig_s)) if self.probe_rig_s else float("nan")
        wall = float(np.mean(self.probe_wall_s)) if self.probe_wall_s else float("nan")
        return {"probes": len(self.choices), "strategy": self.strategy, "model": self.model,
                "curve": [{"n": c["n"], "mae": c["mae"]} | ({"mae_holdout": c["mae_holdout"]} if self.holdout else {})
                          | {"interval": c["interval"], "interval_covers": c["interval_covers"]}
                          for c in self.curve], "log": self.log,
                "mae_kind": self.mae_kind, "stop_reason": self.stop_reason,
                "timing": {"decision_first_s": round(first, 5), "decision_mean_s": round(float(decision.mean()), 5),
                           "decision_max_s": round(float(decision.max()), 5),
                           "probe_rig_mean_s": round(rig, 3), "probe_wall_mean_s": round(wall, 3),
                           "decision_over_probe_rig": round(float(decision.mean()) / rig, 5) if rig > 0 else None},
                "choices": self.choices, "curve_detail": self.curve}


def _stamp(t_ns: int) -> Timestamp:
    ts = Timestamp()
    ts.FromNanoseconds(int(t_ns))
    return ts


def depth_frames(observations: list[DepthObservation]) -> list[DepthFrame]:
    """The rig's scan as the DEM pipeline reads it back from the log: the same DEM either way."""
    return [DepthFrame(o.t_ns, depth_metres(o.depth_mm), o.K, o.T_world_camera, CAMERA_FRAME)
            for o in observations]


def explore_session(cfg: RigConfig, params: ExploreParams, out: Path, protocol: ProbeProtocol | None = None,
                    dem: Dem | None = None, scan_frames: int = 10, realtime: bool = False, progress: bool = True,
                    force: bool = False, max_hours: float = 2.0,
                    holdout: tuple[np.ndarray, np.ndarray] | None = None, inputs: Sequence[Path] = ()) -> ExploreResult:
    """Scan (or take `dem`), probe the held-out footholds (`params.holdout`, unless their labels are given),
    then choose, probe and refit until the budget or the stopping rule ends it. `inputs` (the DEM, the protocol
    file) are never written over."""
    from rig.session import open_rig

    protocol = protocol or ProbeProtocol()
    to_hold_out = params.holdout ** 2 if holdout is None else 0
    check_session_length(params.budget + to_hold_out, protocol, max_hours)
    if dem is None and (scan_frames < 1 or not cfg.depth.present):
        raise ValueError("explore needs a DEM: scan with a depth camera (--scan-frames > 0, depth.kind not none) "
                         "or give one with --dem DEM.npz (footprobe dem)")
    if dem is not None:  # a DEM that gives no candidate fails here, before the log is opened
        check_candidates(dem, params)
    check_outputs(out, force, None, cfg, inputs=inputs)
    # A real rig's candidates come before it connects: their contacts take seconds, and a connected rig that does
    # not tick sends no heartbeat, which its drives' consumer takes for a dead master (EMCY 0x8130, then no enable)
    early = candidate_set(dem, params, None, protocol=protocol, period_s=cfg.drives.sync_period_s) \
        if dem is not None and cfg.mode == "hardware" else None
    with session_log(cfg, out, "explore", realtime=realtime, force=force) as rec, \
            open_rig(cfg, rec, realtime=realtime) as (rig, bench):
        rec.add_metadata("footprobe.protocol", {"json": protocol.model_dump_json()})
        rec.add_metadata("footprobe.explore.params", {"json": params.model_dump_json()})
        if dem is None:
            dem = dem_from_frames(depth_frames(rig.scan(scan_frames)), DemParams())
        truth = sim_truth(bench.terrain, cfg.sim.friction, cfg.sim.collision_cell_m, params.foot_radius_m) \
            if bench is not None else None
        candidates = early if early is not None else \
            candidate_set(dem, params, truth, protocol=protocol, period_s=cfg.drives.sync_period_s)
        prepare(rig)
        prober = Prober(rig, protocol)
        held = None
        if holdout is not None or to_hold_out:  # probed here, or their labels from an earlier session
            xy = holdout[0] if holdout is not None else holdout_points(params.holdout, params.reach_m)
            held, z = describe(dem, xy, params, truth, ids=[f"h{i:03d}" for i in range(len(xy))], protocol=protocol,
                               period_s=cfg.drives.sync_period_s)
            held.mu = np.asarray(holdout[1], dtype=float) if holdout is not None else \
                _probe_holdout(prober, held, z, progress)
            holdout = (xy, held.mu)
        threaded = bench is None or realtime  # the wall clock runs on while the rig decides
        result = _explore(rig, rec, prober, Explorer(candidates, params, held), candidates, progress, threaded)
        result.log, result.holdout = str(out), holdout
        rec.add_metadata("footprobe.explore", {"json": json.dumps(result.as_dict())})
    return result


def _explore(rig: Rig, rec: Recorder, prober: Prober, explorer: Explorer, candidates: Candidates,
             progress: bool, threaded: bool) -> ExploreResult:
    p = explorer.params
    result = ExploreResult(p.strategy, p.model, [], [], "", "", [], [], [], "")
    bar = tqdm(total=p.budget, desc=f"explore ({p.strategy})", unit="probe", disable=not progress, file=sys.stderr)
    last: tuple[int, float] | None = None  # the previous probe's candidate and label
    while True:
        rec.check()  # a full disk stops the session between probes, the foot retracted
        start = time.perf_counter()
        point, choice = _decide(explorer, last, prober, threaded)
        decision = time.perf_counter() - start
        if point is not None:
            _log_progress(rig, rec, point)
            bar.update()
            bar.set_postfix_str(f"{result.choices[-1]['outcome']} mu_F={result.choices[-1]['mu_f']} "
                                f"MAE={point.mae:.3f}")
        if choice is None:
            break
        k, fid = len(result.choices) + 1, candidates.footholds.ids[choice.index]
        x, y = candidates.xy[choice.index]
        z, predicted = float(candidates.z[choice.index]), explorer.predicted(choice.index)
        t_ns = rig.clock.now_ns()
        rec.write("/explore/choices", ExploreChoice(
            timestamp=_stamp(t_ns), index=k, foothold_id=fid, strategy=p.strategy, score=choice.score,
            target_x=float(x), target_y=float(y), target_z=z, predicted_mu_f=predicted,
            candidates=int(explorer.state.available().sum()), decision_time_s=decision, model=p.model), t_ns)
        wall = time.perf_counter()
        res = prober.probe(float(x), float(y), z, fid)
        result.probe_wall_s.append(time.perf_counter() - wall)
        result.probe_rig_s.append((res.t_end_ns - res.t_start_ns) * 1e-9)
        label = _label(res)
        last = (choice.index, label)
        result.decision_s.append(decision)
        result.choices.append({"n": k, "foothold_id": fid, "x": round(float(x), 4), "y": round(float(y), 4),
                               "score": float(choice.score), "predicted_mu_f": _finite(predicted),
                               "outcome": res.outcome, "mu_f": _finite(label), "decision_s": round(decision, 5)})
        if res.outcome == "aborted" and prober.p.on_abort == "stop":
            explorer.observe(*last)
            _log_progress(rig, rec, explorer.curve[-1])
            explorer.stop_reason = "the probe aborted (protocol.on_abort = stop)"
            break
    bar.close()
    result.stop_reason = explorer.stop_reason
    result.curve = curve_json(explorer.curve)
    result.mae_kind = "ground_truth" if explorer.has_truth else "cross_validation"
    return result


def _decide(explorer: Explorer, last: tuple[int, float] | None, prober: Prober,
            threaded: bool) -> tuple[CurvePoint | None, Choice | None]:
    """Refit on the last label and choose the next foothold. On the wall clock this runs on a worker thread
    while the rig keeps ticking, the foot held where the last probe left it: a real drive faults when its
    RPDOs stop for its watchdog's 50 ms, and the sensors' streams must keep being read. In lock-step time
    the simulation simply waits."""
    def step() -> tuple[CurvePoint | None, Choice | None]:
        point = explorer.observe(*last) if last is not None else None
        if explorer.done:
            return point, None
        try:
            return point, explorer.choose()
        except NoCandidateError:
            return point, None

    if not threaded:
        return step()
    with ThreadPoolExecutor(1, thread_name_prefix="explore-decision") as pool:
        future = pool.submit(step)
        prober.hold(future.done)
        return future.result()


def _log_progress(rig: Rig, rec: Recorder, point: CurvePoint) -> None:
    t_ns = rig.clock.now_ns()
    rec.write("/explore/progress", ExploreProgress(
        timestamp=_stamp(t_ns), probes=point.n, labelled=point.labelled, mae=point.mae, mae_kind=point.mae_kind,
        map_change=point.map_change, mae_holdout=point.mae_holdout, interval_half_width=point.interval,
        interval_covers=point.interval_covers), t_ns)


def _probe_holdout(prober: Prober, held: Footholds, z: np.ndarray, progress: bool) -> np.ndarray:
    """Probe the held-out footholds (before any choice): their labels score the curve, never a fit."""
    mu = []
    for k in tqdm(range(len(held)), desc="held-out footholds", unit="probe", disable=not progress, file=sys.stderr):
        x, y = held.xy[k]
        res = prober.probe(float(x), float(y), float(z[k]) if np.isfinite(z[k]) else None, held.ids[k])
        mu.append(_label(res))
    return np.array(mu)


def _label(res: ProbeResult) -> float:
    """The online μ_F of a probe that measured its foothold (contract.probemaths.LABELLED), else NaN."""
    return res.mu_f if res.outcome in LABELLED else float("nan")


def _finite(v: float) -> float | None:
    return round(float(v), 5) if np.isfinite(v) else None


def format_explore(r: dict) -> str:
    t = r["timing"]
    last = next((c["mae"] for c in reversed(r["curve"]) if c["mae"] is not None), None)
    lines = [f"{r['probes']} probes chosen by {r['strategy']} ({r['model']} model): {r['stop_reason']} -> {r['log']}",
             f"  MAE ({r['mae_kind'].replace('_', ' ')}) after the last refit: "
             + ("-" if last is None else f"{last:.4f}"),
             f"  decision {1e3 * t['decision_mean_s']:.1f} ms between probes on average (max "
             f"{1e3 * t['decision_max_s']:.1f}), {100 * (t['decision_over_probe_rig'] or 0):.2f}% of a probe's "
             f"{t['probe_rig_mean_s']:.1f} s of rig time; the first choice {1e3 * t['decision_first_s']:.0f} ms",
             "     n     MAE  90% interval +-  covers"]
    marks = {1, 2, 5, 10, 20, 30, 40, 50, 75, 100, r["probes"]}
    cell = lambda v, fmt: "-" if v is None else format(v, fmt)  # noqa: E731
    lines += [f"  {c['n']:4d}  {cell(c['mae'], '.4f'):>6}  {cell(c.get('interval'), '.3f'):>15}  "
              f"{cell(c.get('interval_covers'), '.0%'):>6}" for c in r["curve"] if c["n"] in marks]
    return "\n".join(lines)


# -- comparing strategies ----------------------------------------------------------------------------------
def compare_paths(out: Path, strategies: list[str]) -> tuple[dict[str, Path], Path]:
    """One log per strategy beside `out` (NAME-<strategy>.mcap) and the plot (NAME.png)."""
    stem = out.with_suffix("")
    return {s: Path(f"{stem}-{s}.mcap") for s in strategies}, Path(f"{stem}.png")


def compare(cfg: RigConfig, params: ExploreParams, out: Path, strategies: list[str] | None = None,
            grid_budget: int = 100, protocol: ProbeProtocol | None = None, dem: Dem | None = None,
            scan_frames: int = 10, progress: bool = True, force: bool = False,
            max_hours: float = 2.0, inputs: Sequence[Path] = ()) -> dict:
    """Each strategy on the same terrain and seed (`grid` with its own `grid_budget`), and the plot."""
    strategies = strategies or list(STRATEGIES)
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown:
        raise ValueError(f"unknown strategies {unknown}; choose from {', '.join(STRATEGIES)}")
    logs, png = compare_paths(out, strategies)
    runs = {s: params.model_copy(update={"strategy": s} | ({"budget": grid_budget, "grid": None}
                                                            if s == "grid" else {})) for s in strategies}
    for s, run in runs.items():
        check_session_length(run.budget, protocol or ProbeProtocol(), max_hours)
        check_outputs(logs[s], force, None, cfg, inputs=inputs)
    check_output(png, [*inputs, *cfg.files()], force)
    rows, holdout = [], None  # the first session checks the DEM before its log opens: nothing is written before
    for s, run in runs.items():  # the first session probes the held-out footholds; the others reuse their labels
        result = explore_session(cfg, run, logs[s], protocol, dem, scan_frames, progress=progress, force=force,
                                 max_hours=max_hours, holdout=holdout, inputs=inputs)
        holdout, r = result.holdout, result.as_dict()
        rows.append({"name": s, "curve": r["curve"], "log": r["log"], "probes": r["probes"],
                     "mae_kind": r["mae_kind"], "timing": r["timing"]})
    plot = curve_figure(rows, png, force)
    refs = {key: reference(rows, key) for key in _metrics(rows)}
    return {"strategies": rows, "plot": str(plot), "reference": refs.get("mae"),
            "reference_holdout": refs.get("mae_holdout")}


def _metrics(rows: list[dict]) -> list[str]:
    return ["mae"] + (["mae_holdout"] if rows and rows[0]["curve"] and "mae_holdout" in rows[0]["curve"][0] else [])


SETTLED = 0.01  # "settled": within 1% of the grid's final MAE, and staying there


def reference(rows: list[dict], key: str = "mae") -> dict | None:
    """The grid's MAE at its last probe; the fewest probes at which each other strategy reaches it, and at
    which each strategy (the grid too) comes within 1% of it for good (None: never, or not before its end)."""
    grid = next((r for r in rows if r["name"] == "grid"), None)
    if grid is None or not grid["curve"] or grid["curve"][-1][key] is None:
        return None
    target, n_grid = grid["curve"][-1][key], grid["curve"][-1]["n"]
    reach = {r["name"]: next((c["n"] for c in r["curve"] if c[key] is not None and c[key] <= target), None)
             for r in rows if r["name"] != "grid"}
    return {"grid_probes": n_grid, "grid_mae": target, "probes_to_reach": reach,
            "probes_to_settle": {r["name"]: settled_at(r["curve"], key, (1 + SETTLED) * target) for r in rows}}


def settled_at(curve: list[dict], key: str, bound: float) -> int | None:
    """The first n from which every later MAE is within `bound`."""
    values = [(c["n"], c[key]) for c in curve if c[key] is not None]
    n = None
    for k, v in reversed(values):
        if v > bound:
            break
        n = k
    return n


def curve_figure(rows: list[dict], png: Path, force: bool = False) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = _metrics(rows)
    fig, axes = plt.subplots(1, len(metrics), figsize=(6.5 * len(metrics), 4.2), dpi=110, layout="constrained",
                             squeeze=False)
    kind = rows[0]["mae_kind"].replace("_", " ") if rows else ""
    titles = {"mae": f"against the {kind}" if kind != "ground truth" else "against the ground-truth map (oracle)",
              "mae_holdout": "on the held-out probed footholds"}
    for ax, key in zip(axes[0], metrics, strict=True):
        for r in rows:
            n = [c["n"] for c in r["curve"] if c[key] is not None]
            m = [c[key] for c in r["curve"] if c[key] is not None]
            ax.plot(n, m, label=r["name"], lw=2.0 if r["name"] != "grid" else 1.2,
                    ls="--" if r["name"] == "grid" else "-")
        ref = reference(rows, key)
        if ref:
            ax.axhline(ref["grid_mae"], color="k", lw=0.6, ls=":", label=f"grid at {ref['grid_probes']} probes")
        ax.set_xlabel("probes")
        ax.set_ylabel("MAE of μ_F")
        ax.set_title(titles[key], fontsize=10)
        ax.set_yscale("log")
        ax.legend(fontsize=8)
        ax.grid(True, which="both", lw=0.3)
    return save_figure(fig, png, force=force)


def format_compare(result: dict) -> str:
    """The learning curves as a table: the MAE after 10, 25 and 50 probes and after the last, per strategy
    (with held-out footholds, their MAE on a second line)."""
    lines = [f"learning curves -> {result['plot']}", "  strategy     probes   MAE@10   MAE@25   MAE@50  MAE@last"]
    fmt = lambda v: "       -" if v is None else f"{v:8.4f}"  # noqa: E731
    for r in result["strategies"]:
        for key, name in (("mae", r["name"]), ("mae_holdout", "  held out")):
            if r["curve"] and key in r["curve"][0]:
                at = {c["n"]: c[key] for c in r["curve"]}
                lines.append(f"  {name:<12} {r['probes']:6d} {fmt(at.get(10))} {fmt(at.get(25))} {fmt(at.get(50))}  "
                             f"{fmt(r['curve'][-1][key])}")
    for key, what in (("reference", "MAE"), ("reference_holdout", "held-out MAE")):
        ref = result.get(key)
        if ref:
            reach = ", ".join(f"{k} {'-' if v is None else v}" for k, v in ref["probes_to_reach"].items())
            settle = ", ".join(f"{k} {'-' if v is None else v}" for k, v in ref["probes_to_settle"].items())
            lines.append(f"the grid's {what} after {ref['grid_probes']} probes ({ref['grid_mae']:.4f}) is reached "
                         f"after: {reach}; within 1% of it for good after: {settle}")
    return "\n".join(lines)
