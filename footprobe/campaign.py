"""Campaigns: many probe sessions on Dask's distributed engine, a manifest, resume, and the analysis fanned out.

A campaign is the product of terrains x frictions x seeds x foothold sets, one probe session (one MCAP log) per
combination. Sessions are Dask tasks: on an embedded `LocalCluster` (one worker process per core) by default, or
on a running cluster (`--scheduler tcp://HOST:8786`) unchanged. `DIR/manifest.parquet` gets one row per session,
rewritten atomically as each one finishes; running the same command again skips what is done.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from contract.probemaths import ProbeProtocol
from footprobe.engine import check_scheduler, engine
from logformat.topics import STOPPED_METADATA

CAMPAIGN_METADATA = "footprobe.campaign"
MANIFEST = "manifest.parquet"


MAX_SESSIONS = 100_000  # a campaign's manifest and its plan are built whole: this bounds them


class CampaignConfig(BaseModel):
    """CAMPAIGN.toml: the sessions are the product of the lists."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    terrains: list[str] = Field(["flat"], min_length=1, description="flat, incline:<deg>, blocks, natural or FILE.npz")
    frictions: list[float] = Field([0.8], min_length=1)
    seeds: list[int] = Field([0], min_length=1)
    footholds: list[str] = Field(["grid:2x2"], min_length=1, description="grid:NxM or FILE.csv")
    protocol: ProbeProtocol = Field(default_factory=ProbeProtocol)
    mode: Literal["sim", "twin"] = Field("sim", description="the virtual rig's mode (a real rig is one rig)")
    scan_frames: int = Field(10, ge=0, le=10_000)
    max_sessions: int | None = Field(None, ge=1, description="run at most this many of the product")

    @field_validator("frictions")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        if any(f <= 0 for f in v):
            raise ValueError("every friction must be > 0")
        return v

    @field_validator("terrains")
    @classmethod
    def _terrains_exist(cls, v: list[str]) -> list[str]:
        from contract.terrain import parse_terrain

        for spec in v:
            parse_terrain(spec)
        return v

    @field_validator("footholds")
    @classmethod
    def _footholds_exist(cls, v: list[str]) -> list[str]:
        from rig.experiment import parse_footholds

        for spec in v:
            parse_footholds(spec)
        return v

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> CampaignConfig:
        from contract.configfile import beside, load_toml

        def files_beside(data: dict) -> None:
            for key, suffixes in (("terrains", (".npz",)), ("footholds", (".csv",))):  # files beside the TOML
                if isinstance(data.get(key), list):
                    data[key] = [beside(Path(path), v, suffixes) if isinstance(v, str) else v for v in data[key]]

        return load_toml(cls, path, prepare=files_beside)

    @model_validator(mode="after")
    def _bounded_and_named_apart(self) -> CampaignConfig:
        """At most MAX_SESSIONS sessions, each with its own name (its log's): checked before anything is made."""
        total = len(self.terrains) * len(self.frictions) * len(self.seeds) * len(self.footholds)
        if min(total, self.max_sessions or total) > MAX_SESSIONS:
            raise ValueError(f"the campaign is {total} sessions; at most {MAX_SESSIONS} (set max_sessions to run "
                             "part of it)")
        seen: dict[str, Session] = {}
        for s in self.sessions():
            if (other := seen.setdefault(s.name, s)) is not s:
                raise ValueError(f"sessions {other} and {s} would both be {s.name}.mcap: make the values differ "
                                 "in their first 6 significant digits")
        return self

    def sessions(self) -> list[Session]:
        """The product in its order, the first `max_sessions` of it (never built whole beyond those)."""
        product = itertools.product(self.terrains, self.frictions, self.seeds, self.footholds)
        return [Session(*p) for p in itertools.islice(product, self.max_sessions or MAX_SESSIONS)]


@dataclass(frozen=True)
class Session:
    terrain: str
    friction: float
    seed: int
    footholds: str

    @property
    def name(self) -> str:
        """The log's file name, from the parameters (a file's stem stands for the file)."""
        def slug(spec: str) -> str:
            return re.sub(r"[^A-Za-z0-9.]+", "-", Path(spec).stem if spec.endswith((".npz", ".csv")) else spec)

        return f"{slug(self.terrain)}_mu{self.friction:g}_seed{self.seed}_{slug(self.footholds)}"

    def config_hash(self, campaign: CampaignConfig) -> str:
        """What makes a log this session's: its parameters, the protocol, the mode and the scan."""
        body = json.dumps([asdict(self), campaign.protocol.model_dump(mode="json"), campaign.mode,
                           campaign.scan_frames], sort_keys=True)
        return hashlib.sha256(body.encode()).hexdigest()[:16]


@dataclass
class Row:
    """One manifest row."""

    name: str
    terrain: str
    friction: float
    seed: int
    footholds: str
    status: Literal["done", "failed", "pending"]
    log: str
    config_hash: str
    error: str = ""
    slipped: int = 0
    held: int = 0
    slipped_normal: int = 0
    aborted: int = 0
    mu_f_median: float = math.nan
    wall_time_s: float = math.nan
    sim_time_s: float = math.nan

    @classmethod
    def from_manifest(cls, record: dict) -> Row:
        return cls(**{k: record[k] for k in cls.__dataclass_fields__ if k in record})


# -- one session, in a worker ------------------------------------------------------------------------------
def run_session(session: Session, campaign: CampaignConfig, out_dir: str, stop_event: str | None = None) -> Row:
    """A worker's task: one probe session into `out_dir`. Any error becomes a `failed` row with its one line.
    `stop_event`: the name of the Dask event by which the driver stops its sessions between probes; a stopped
    session's log is closed and set aside, and its row stays `pending`."""
    from rig.config import RigConfig, SimConfig
    from rig.experiment import SessionStopped, parse_footholds, probe_session

    log = Path(out_dir) / f"{session.name}.mcap"
    row = _row(session, campaign, log, "failed")
    stop = _stop_asked(stop_event)
    if stop():  # queued when the driver stopped: nothing to close
        row.status, row.error = "pending", "interrupted before it started"
        return row
    start = time.perf_counter()
    _keep_aside(log)  # Dask reran this task after its worker died: that attempt's partial log stays, renamed
    try:
        cfg = RigConfig(mode=campaign.mode, sim=SimConfig(terrain=session.terrain, friction=session.friction,
                                                          seed=session.seed))
        summary, _ = probe_session(cfg, parse_footholds(session.footholds), log, campaign.protocol,
                                   scan_frames=campaign.scan_frames, progress=False, force=True, stop=stop,
                                   metadata={CAMPAIGN_METADATA: {"config_hash": row.config_hash,
                                                                 "session": json.dumps(asdict(session))}})
    except SessionStopped as exc:
        aside = _set_aside(log, "interrupted")
        row.status, row.error = "pending", f"interrupted after {exc.probes} of {exc.planned} probes ({aside.name})"
        return row
    except Exception as exc:  # a failed session is a row, the campaign goes on
        row.error = _one_line(exc)
        return row
    row.status, row.wall_time_s, row.sim_time_s = "done", time.perf_counter() - start, summary["sim_time_s"]
    _outcomes(row, log)
    return row


def _stop_asked(name: str | None) -> Callable[[], bool]:
    """Whether the driver has set its stop event; asked once per probe (a round trip to the scheduler)."""
    if name is None:
        return lambda: False
    from distributed import Event

    event = Event(name)
    return event.is_set


def _set_aside(log: Path, why: str) -> Path:
    """`NAME.mcap` → `NAME.WHY-STAMP.mcap`: still a log every tool opens, no longer the session's."""
    aside = log.with_name(f"{log.stem}.{why}-{_stamp()}{log.suffix}")
    log.rename(aside)
    return aside


def _keep_aside(log: Path) -> None:
    """A killed worker's partial log is kept for `footprobe recover`, under a new name; its session reruns."""
    from contract.output import partial_path

    partial = partial_path(log)
    if partial.exists():
        partial.rename(partial.with_name(f"{partial.name}.{_stamp()}"))


def _stamp() -> str:
    """When and by which process a log was set aside: two workers never pick one name."""
    return f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}"


def _one_line(exc: BaseException) -> str:
    from contract.configfile import describe

    text = describe(exc) if isinstance(exc, ValidationError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())


def _row(session: Session, campaign: CampaignConfig, log: Path, status: str) -> Row:
    return Row(session.name, session.terrain, session.friction, session.seed, session.footholds, status,  # type: ignore[arg-type]  # status is one of the Literal values
               log.name, session.config_hash(campaign))  # relative to the folder: a copied folder is whole


def _outcomes(row: Row, log: Path) -> None:
    """Probe counts by outcome and the μ_F median, from the log's RESULT events."""
    import numpy as np

    from contract.probemaths import RAMP_MEASURED, Outcome
    from logformat.messages.probe_pb2 import ProbeEvent
    from logformat.reader import Log
    from logformat.topics import OUTCOME_NAMES

    with Log.open(log) as lg:
        results = [e for e in lg.events() if e.kind == ProbeEvent.RESULT]
    names = [OUTCOME_NAMES.get(e.outcome, "incomplete") for e in results]
    for outcome in Outcome:
        setattr(row, outcome.value, names.count(outcome))
    mu = [e.mu_f for e, n in zip(results, names, strict=True) if n in RAMP_MEASURED]
    row.mu_f_median = float(np.median(mu)) if mu else math.nan


def recorded(log: Path, config_hash: str) -> dict[str, dict[str, str]] | None:
    """The metadata of `log` if it is whole (footer, index) and was recorded for this session's configuration;
    whether it ran to its end is whether it lacks `STOPPED_METADATA`."""
    from contract.errors import LogError
    from logformat.reader import Log

    if not log.is_file():
        return None
    try:
        with Log.open(log) as lg:
            meta = lg.metadata()
    except LogError:
        return None
    return meta if meta.get(CAMPAIGN_METADATA, {}).get("config_hash") == config_hash else None


# -- the driver ----------------------------------------------------------------------------------------------
@dataclass
class CampaignResult:
    sessions: int
    done: int
    failed: int
    skipped: int
    wall_time_s: float
    manifest: str

    def as_dict(self) -> dict:
        return asdict(self)


def run_campaign(campaign: CampaignConfig, out: Path, workers: int | None = None, scheduler: str | None = None,
                 retry_failed: bool = False, progress: bool = True,
                 on_client: Callable[[Any], None] | None = None, force: bool = False) -> CampaignResult:
    """Every session not already done, on Dask; the manifest rewritten as each finishes. A folder whose manifest
    holds sessions this campaign does not have is another campaign's: refused unless `force` (their rows go)."""
    sessions = campaign.sessions()
    previous = {r["name"]: r for r in read_manifest(out)}
    foreign = sorted(set(previous) - {s.name for s in sessions})
    if foreign and not force:
        raise ValueError(f"{out} holds another campaign: {len(foreign)} of its sessions ({foreign[0]}, ...) are not "
                         "in this one; choose another -o, or pass --force to drop their rows from the manifest")
    if scheduler is not None:
        check_scheduler(scheduler)  # before the folder and its manifest are made: a wrong address leaves nothing
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with driver_lock(out):
        rows, todo = _plan(campaign, sessions, out, previous, retry_failed)
        write_manifest(out, rows)
        skipped = len(sessions) - len(todo)
        _run(campaign, out, sessions, rows, todo, workers, scheduler, progress, on_client)
    statuses = [r.status for r in rows.values()]
    return CampaignResult(len(sessions), statuses.count("done"), statuses.count("failed"), skipped,
                          round(time.perf_counter() - start, 3), str(out / MANIFEST))


@contextlib.contextmanager
def driver_lock(out: Path) -> Iterator[None]:
    """One driver per campaign folder: two would set each other's sessions aside as left over."""
    from contract.output import hold_writing_lock

    path = out / ".campaign.lock"
    path.touch()
    try:
        lock = hold_writing_lock(path)
    except BlockingIOError:
        raise ValueError(f"another campaign driver is running on {out}: wait for it to finish, or choose "
                         "another -o") from None
    try:
        yield
    finally:
        if lock is not None:
            lock.close()


def _run(campaign: CampaignConfig, out: Path, sessions: list[Session], rows: dict[str, Row], todo: list[Session],
         workers: int | None, scheduler: str | None, progress: bool, on_client: Callable[[Any], None] | None) -> None:
    """The sessions to do, on Dask; each finished one's row into the manifest at once. Interrupted (Ctrl-C,
    SIGTERM), the driver stops its sessions between probes and waits for their logs to close."""
    from distributed import Event, as_completed
    from tqdm import tqdm

    skipped = len(sessions) - len(todo)
    with engine(workers, scheduler) if todo else contextlib.nullcontext() as client:
        if on_client is not None and client is not None:
            on_client(client)
        stop = f"footprobe-stop-{os.getpid()}-{time.time_ns()}"  # this driver's, on a shared scheduler too
        futures: dict[Any, Session] = {}
        bar = tqdm(total=len(sessions), initial=skipped, desc="sessions", unit="session", disable=not progress,
                   file=sys.stderr)
        try:
            if client is None:  # nothing to do
                return
            for s in todo:
                futures[client.submit(run_session, s, campaign, str(out), stop, pure=False,
                                      key=f"session-{s.name}")] = s
            for future in as_completed(futures):
                _record(campaign, out, rows, futures, future)
                bar.update()
        except KeyboardInterrupt:
            running = [f for f in futures if not f.done()]
            print(f"\nstopping: {len(running)} session(s) close their logs after the probe in progress (at most "
                  f"{STOP_GRACE_S:g} s)", file=sys.stderr, flush=True)
            Event(stop, client=client).set()
            _drain(campaign, out, rows, futures, running)
            raise
        finally:
            bar.close()


STOP_GRACE_S = 120.0  # a probe runs at most max_hold_s + ramps, faster than real time in simulation


def _record(campaign: CampaignConfig, out: Path, rows: dict[str, Row], futures: dict[Any, Session],
            future: Any) -> None:
    s = futures[future]
    try:
        row = future.result()
    except Exception as exc:  # the worker died under it (memory, a kill): a failed row
        row = _row(s, campaign, out / f"{s.name}.mcap", "failed")
        row.error = _one_line(exc)
    rows[s.name] = row
    write_manifest(out, rows)  # atomic: a killed campaign loses no finished row


def _drain(campaign: CampaignConfig, out: Path, rows: dict[str, Row], futures: dict[Any, Session],
           running: list[Any]) -> None:
    """The stopped sessions' rows, as each returns; what outlasts the grace period is killed with the cluster
    (its `.partial` log is set aside on the next run)."""
    from distributed import as_completed

    try:
        for future in as_completed(running, timeout=STOP_GRACE_S):
            _record(campaign, out, rows, futures, future)
    except TimeoutError:
        pass


def _plan(campaign: CampaignConfig, sessions: list[Session], out: Path, previous: dict[str, dict],
          retry_failed: bool) -> tuple[dict[str, Row], list[Session]]:
    """Rows for every session (done ones kept, the rest pending) and the sessions to run."""
    rows: dict[str, Row] = {}
    todo = []
    for s in sessions:
        log = out / f"{s.name}.mcap"
        row = _row(s, campaign, log, "pending")
        old = previous.get(s.name)
        meta = recorded(log, row.config_hash)
        if meta is not None and STOPPED_METADATA not in meta:
            if old is not None and old.get("status") == "done":
                row = Row.from_manifest(old)
            else:  # finished after the last manifest write: its row comes from the log
                row.status = "done"
                _outcomes(row, log)
            rows[s.name] = row
            continue
        if old is not None and old.get("status") == "failed" and not retry_failed:
            rows[s.name] = Row.from_manifest(old)
            continue
        if meta is not None:  # stopped, and the driver died before the worker set it aside
            _set_aside(log, "interrupted")
        if log.exists():
            raise ValueError(f"{log} exists but is not this campaign's session (another configuration); move it "
                             "away or choose another -o")
        _keep_aside(log)
        rows[s.name] = row
        todo.append(s)
    return rows, todo


# -- the manifest --------------------------------------------------------------------------------------------
def read_manifest(out: Path) -> list[dict]:
    import pyarrow.parquet as pq

    path = out / MANIFEST
    if not path.exists():
        return []
    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as exc:  # pyarrow's ArrowInvalid is a ValueError
        raise ValueError(f"{path} is not a readable manifest: {exc}") from None
    missing = [f for f in Row.__dataclass_fields__ if f not in table.column_names]
    if missing:
        raise ValueError(f"{path} is not a footprobe campaign manifest: it has no {', '.join(missing)} column")
    return table.to_pylist()


def write_manifest(out: Path, rows: dict[str, Row]) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from contract.output import atomic_output

    fields = list(Row.__dataclass_fields__)
    records = [{f: getattr(r, f) for f in fields} for r in rows.values()]
    table = pa.Table.from_pylist(records) if records else pa.table({f: pa.array([], pa.string()) for f in fields})
    with atomic_output(out / MANIFEST, force=True) as tmp:
        pq.write_table(table, tmp)
    return out / MANIFEST


# -- the report ----------------------------------------------------------------------------------------------
def write_report(folder: Path, force: bool = False) -> Path:
    """DIR/report.md: the sessions' table and μ_F against terrain and friction (DIR/report.png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from contract.output import check_output, save_figure, write_text

    rows = read_manifest(folder)
    if not rows:
        raise ValueError(f"{folder} has no {MANIFEST}: not a campaign folder")
    for path in (folder / "report.md", folder / "report.png"):  # both refused, or both written
        check_output(path, [folder / MANIFEST], force)
    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=110)
    for terrain in sorted({r["terrain"] for r in rows}):
        done = [r for r in rows if r["terrain"] == terrain and r["status"] == "done"]
        pts = sorted((r["friction"], r["mu_f_median"]) for r in done)
        if pts:
            ax.plot(*zip(*pts, strict=True), "o-", label=terrain)
    ax.set_xlabel("simulated friction μ")
    ax.set_ylabel("median μ_F of the session")
    if ax.get_lines():
        ax.legend(fontsize=8)
    else:  # nothing to plot yet: say so on the figure, not in a matplotlib warning
        ax.text(0.5, 0.5, "no session finished yet", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    save_figure(fig, folder / "report.png", force=force)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "failed", "pending")}
    lines = ["# Campaign report", "", f"{len(rows)} sessions: {counts['done']} done, {counts['failed']} failed, "
             f"{counts['pending']} pending.", "", "![mu_F against terrain and friction](report.png)", "",
             "| session | status | slipped | held | slipped_normal | aborted | mu_F median | wall s | sim s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r['name']} | {r['status']}{' (' + r['error'] + ')' if r['error'] else ''} | {r['slipped']} | "
              f"{r['held']} | {r['slipped_normal']} | {r['aborted']} | {r['mu_f_median']:.3f} | "
              f"{r['wall_time_s']:.1f} | {r['sim_time_s']:.1f} |" for r in rows]
    return write_text(folder / "report.md", "\n".join(lines) + "\n", force=force)
