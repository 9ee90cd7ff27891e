"""The error budget of μ_F prediction on the virtual rig (issue #26): where the error of a geometric predictor
comes from, each source measured against the simulator's ground truth, not guessed.

    .venv/bin/python bench/bench_budget.py [--data logs/budget] [--seeds 5]

The same 25 footholds (a 5 x 5 grid over ±8 cm) of one `natural` and one `blocks` terrain (saved as .npz, so
every session meets the same terrain) are probed under `--seeds` noise seeds (the F/T, tracker and drive
models); inclines 0-30° by `footprobe incline`. Sessions go to `--data` the first time and are reused.
Per terrain, MAE against every label:

- the floor: each label against its foothold's median over the seeds, what no predictor of the foothold can beat;
- the planar oracle: tan(atan μ - α), α the ground truth's contact slope (the `oracle` model);
- the contact set without the sweep: the smallest capacity over the directions, true friction;
- with the sweep: the protocol's first exceedance (`forward_oracle`);
- at the landing: the same where the tracked foot rested when the normal ramp began, not at the target;
- on the DEM: the contacts from the scan's DEM, true friction (the DEM's error);
- fitted: the `forward` model, its friction fitted to these labels (the friction's error);
- what is left after the landing is the dynamics (the sweep's ticks, the slip's detection, the soft contact).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GRID = [(f"b{i}{j}", float(x), float(y)) for j, y in enumerate(np.linspace(-0.08, 0.08, 5))
        for i, x in enumerate(np.linspace(-0.08, 0.08, 5))]
ANGLES = (0, 10, 20, 30)


def sessions(data: Path, seeds: int) -> dict[str, list[Path]]:
    from contract.terrain import load_terrain

    data.mkdir(parents=True, exist_ok=True)
    csv = data / "footholds.csv"
    if not csv.exists():
        csv.write_text("id,x,y\n" + "".join(f"{g},{x:.4f},{y:.4f}\n" for g, x, y in GRID))
    jobs: dict[str, list[tuple[Path, list[str]]]] = {}
    for name in ("natural", "blocks"):
        terrain = data / f"{name}.npz"
        if not terrain.exists():
            terrain.write_bytes(load_terrain(name, seed=0).to_npz())
        jobs[name] = [(data / f"{name}_s{s}.mcap", ["probe", "--terrain", str(terrain), "--footholds", str(csv),
                                                     "--seed", str(s)]) for s in range(1, seeds + 1)]
    jobs["incline"] = [(data / f"incline_s{s}.mcap", ["incline", "--angles", ",".join(map(str, ANGLES)),
                                                      "--cycles", "5", "--seed", str(s)]) for s in range(1, seeds + 1)]
    todo = [(out, args) for runs in jobs.values() for out, args in runs if not out.exists()]
    running: list[subprocess.Popen] = []
    for out, args in todo:  # two at a time: the machine's two cores
        while len(running) >= 2:
            running.pop(0).wait()
        running.append(subprocess.Popen([sys.executable, "-m", "footprobe", *args, "-o", str(out)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    for proc in running:
        proc.wait()
    missing = [str(out) for runs in jobs.values() for out, _ in runs if not out.exists()]
    if missing:
        raise SystemExit(f"sessions failed: {', '.join(missing)}")
    return {name: [out for out, _ in runs] for name, runs in jobs.items()}


def landings(path: Path) -> dict[str, np.ndarray]:
    """Where the tracked foot rested (x, y) when each probe's normal ramp began, by foothold id."""
    from analysis.labels import probe_events
    from contract.leg import MARKERS, foot_from_markers
    from logformat.messages.probe_pb2 import ProbeEvent, ProbePhase
    from logformat.reader import Log

    with Log.open(path) as log:
        events = probe_events(log)
        mk = log.series("/tracker/markers", ("marker_id", "x", "y", "z", "visible"))
    frames = np.unique(mk["t_ns"])
    out = {}
    for evs in events.values():
        start = next((t for t, ev in evs if ev.kind == ProbeEvent.PHASE and ev.phase == ProbePhase.NORMAL_RAMP), None)
        if start is None:
            continue
        t = frames[min(np.searchsorted(frames, start), len(frames) - 1)]
        at = mk["t_ns"] == t
        pos = np.zeros((len(MARKERS), 3))
        visible = np.zeros(len(MARKERS), dtype=bool)
        ids = mk["marker_id"][at].astype(int)
        pos[ids] = np.stack([mk[c][at] for c in "xyz"], axis=-1)
        visible[ids] = mk["visible"][at].astype(bool)
        foot = foot_from_markers(pos, visible, np.asarray(MARKERS))
        if foot is not None:
            out[evs[0][1].foothold_id] = foot[:2]
    return out


def budget(name: str, logs: list[Path]) -> dict[str, float]:
    from analysis.dem import dem_from_log, ground_truth, terrain_dem
    from analysis.footholds import Footholds, contact_slope
    from analysis.forward import SIM_CONTACT_TOLERANCE_M, foothold_contacts, forward_mu_f
    from analysis.labels import label_log, log_protocol
    from analysis.predictors import ForwardModel, fit_on, predict_on
    from contract.contact import capacity, sweep_directions
    from contract.probemaths import LABELLED, planar_mu_f
    from contract.terrain import collision_terrain
    from logformat.reader import Log

    with Log.open(logs[0]) as log:
        protocol, terrain, config = log_protocol(log), ground_truth(log), log.config() or {}
    assert terrain is not None, "a virtual-rig log carries its ground truth"
    mu_true = float(config["sim"]["friction"])
    surface = terrain_dem(collision_terrain(terrain, float(config["sim"]["collision_cell_m"])))
    from analysis.dem import foot_surface

    foot = foot_surface(terrain_dem(terrain))
    ids = [g for g, _, _ in GRID]
    xy = np.array([[x, y] for _, x, y in GRID])
    labels = np.full((len(logs), len(ids)), np.nan)
    landed = np.full((len(logs), len(ids), 2), np.nan)
    for s, path in enumerate(logs):
        found = {lb.foothold_id: lb for lb in label_log(path)[0]}
        land = landings(path)
        for f, g in enumerate(ids):
            lb = found.get(g)
            if lb is not None and lb.outcome in LABELLED:
                labels[s, f] = lb.mu_f
            if g in land:
                landed[s, f] = land[g]
    known = np.isfinite(labels)

    def err(pred: np.ndarray) -> float:
        pred = np.broadcast_to(pred, labels.shape)
        ok = known & np.isfinite(pred)
        return float(np.mean(np.abs(pred[ok] - labels[ok])))

    contacts = foothold_contacts(surface, xy, tolerance=SIM_CONTACT_TOLERANCE_M, cell_m=surface.cell_size,
                                 settle_mu=mu_true)
    theta = sweep_directions(protocol.start_direction_rad, protocol.rotation_hz)
    no_sweep = np.minimum(protocol.max_mu, np.nanmin(capacity(contacts, mu_true, theta), axis=1))
    at_land = np.stack([forward_mu_f(foothold_contacts(surface, landed[s], tolerance=SIM_CONTACT_TOLERANCE_M,
                                                       cell_m=surface.cell_size, settle_mu=mu_true), mu_true, protocol)
                        for s in range(len(logs))])
    dem_contacts = foothold_contacts(dem_from_log(logs[0]), xy)
    fh = Footholds(np.repeat(xy[None], len(logs), 0).reshape(-1, 2), np.zeros((labels.size, 1)), labels.ravel(),
                   contacts=np.repeat(dem_contacts[None], len(logs), 0).reshape(-1, *dem_contacts.shape[1:]),
                   protocol=protocol)
    fitted = fit_on(ForwardModel(protocol=fh.protocol, period_s=fh.period_s), fh)
    offsets = np.linalg.norm(landed - xy[None], axis=-1)
    row = {
        "floor (repeatability)": err(np.nanmedian(labels, axis=0)),
        "planar oracle": err(planar_mu_f(mu_true, contact_slope(foot, xy))),
        "contact set, no sweep": err(no_sweep),
        "+ sweep (forward_oracle)": err(forward_mu_f(contacts, mu_true, protocol)),
        "+ where the foot landed": err(at_land),
        "forward on the DEM, true μ": err(forward_mu_f(dem_contacts, mu_true, protocol)),
        f"forward, fitted μ {fitted.friction_:.3f}": err(predict_on(fitted, fh).reshape(labels.shape)),
    }
    print(f"{name}: {len(logs)} seeds x {len(ids)} footholds, {int(known.sum())} labels; landing "
          f"{1e3 * np.nanmedian(offsets):.1f} mm from the target (median; 90th percentile "
          f"{1e3 * np.nanpercentile(offsets, 90):.1f} mm)")
    for k, v in row.items():
        print(f"  {k:34s} MAE {v:.4f}")
    return row


def incline(logs: list[Path]) -> None:
    from analysis.labels import label_log, log_protocol
    from contract.contact import capacity_one_contact, sweep_label
    from contract.probemaths import planar_mu_f
    from logformat.reader import Log

    with Log.open(logs[0]) as log:
        protocol, config = log_protocol(log), log.config() or {}
    mu = float(config["sim"]["friction"])
    theta = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    labels = [lb for path in logs for lb in label_log(path)[0] if lb.outcome in ("slipped", "held")]
    print(f"incline: {len(logs)} seeds x 5 cycles per angle")
    for angle in ANGLES:
        got = np.array([lb.mu_f for lb in labels if lb.foothold_id.startswith(f"incline{angle:g}_")])
        if not len(got):
            continue
        a = np.radians(angle)
        swept, _ = sweep_label(capacity_one_contact(np.array([-np.sin(a), 0.0, np.cos(a)]), mu, theta),
                               protocol.tangential_ramp_per_s, protocol.rotation_hz, protocol.start_direction_rad,
                               protocol.max_mu)
        planar = float(planar_mu_f(mu, a))
        print(f"  {angle:2d} deg: {len(got)} labels {got.min():.3f}-{got.max():.3f}; sweep {swept:.3f} (largest "
              f"miss {np.abs(got - swept).max():.3f}, goal <= 0.02); planar {planar:.3f} (largest miss "
              f"{np.abs(got - planar).max():.3f}); floor {np.mean(np.abs(got - np.median(got))):.4f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=ROOT / "logs" / "budget")
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    logs = sessions(args.data, args.seeds)
    for name in ("natural", "blocks"):
        budget(name, logs[name])
    incline(logs["incline"])


if __name__ == "__main__":
    main()
