"""Live view of a running session: the Foxglove app over Foxglove's WebSocket server, or the rerun viewer.

    with Recorder(path) as rec:
        live = open_live(LiveConfig(kind="foxglove"), rec)   # prints where to connect
        ...                                                    # the session
        live.stop()                                            # with the session: servers and viewers

- ``foxglove``: foxglove-sdk's WebSocket server, streaming the log's channels and schemas as they are written,
  at most ``foxglove_rate_hz`` ticks per topic and wall-clock second (all of a tick's messages together). A
  slow client loses its oldest messages (the server's backlog per client); it never holds up the writer.
- ``rerun``: the replay's entities (``analysis.replay``: leg, force arrows, markers, plots, depth, events) to
  a rerun viewer through a gRPC server: a spawned viewer where there is a display, else the web viewer on
  127.0.0.1. The recorder hands messages to a bounded queue (a full queue drops the oldest) and a thread of
  its own logs them, at most ``rate_hz`` updates per second of wall time whatever the simulation's speed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from contract import viewer
from contract.urdf import CAMERA_FRAME
from logformat.header import protobuf_channel
from logformat.messages.markers_pb2 import MarkerSample
from logformat.topics import TOPICS
from logformat.writer import Recorder

if TYPE_CHECKING:
    from google.protobuf.message import Message

    from logformat.messages.probe_pb2 import ProbeEvent

log = logging.getLogger(__name__)


class LiveConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    kind: Literal["foxglove", "rerun"] = "foxglove"
    host: str = Field("127.0.0.1", description="bind address; loopback unless you mean to share the session")
    port: int | None = Field(None, ge=0, le=65535, description="foxglove: the WebSocket port (default 8765); "
                                                              "rerun: the web viewer port (default 9090)")
    grpc_port: int = Field(9876, ge=0, le=65535, description="rerun: the gRPC port viewers connect to")
    rate_hz: float = Field(10.0, gt=0, le=100, description="rerun: 3-D scene updates per wall-clock second")
    plot_rate_hz: float = Field(50.0, gt=0, le=1000, description="rerun: plot samples per wall-clock second")
    foxglove_rate_hz: float = Field(200.0, ge=0, description="foxglove: ticks per wall-clock second and topic "
                                                             "(0: every message)")
    queue_size: int = Field(2048, gt=0, description="rerun: messages waiting for the viewer before the oldest go")

    @model_validator(mode="after")
    def _default_port(self) -> LiveConfig:
        if self.port is None:
            self.port = 8765 if self.kind == "foxglove" else 9090
        return self

    @property
    def live_port(self) -> int:
        """The port (the validator above fills in the kind's default)."""
        assert self.port is not None
        return self.port


def check_ports(cfg: LiveConfig) -> None:
    """Refuse a taken port before the session opens anything (the log included)."""
    ports = {"--live-port": cfg.live_port} | ({"--live-grpc-port": cfg.grpc_port} if cfg.kind == "rerun" else {})
    viewer.check_ports(cfg.host, ports, f"{cfg.kind} live view")


class LiveView:
    url = ""

    def stop(self) -> None:
        pass


class FoxgloveLive(LiveView):
    """Foxglove's WebSocket server on a context of its own, whose channels mirror the log's (same topics,
    same schemas), fed at most `rate_hz` ticks per topic and wall-clock second: the Foxglove app draws at
    screen rate, and fanning every message of a simulation running at several times real time out to a
    client cost the loop a quarter of its speed (measured: bench/bench_rig.py)."""

    def __init__(self, cfg: LiveConfig, recorder: Recorder) -> None:
        import foxglove

        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="footprobe", host=cfg.host, port=cfg.port, context=self.context)
        except RuntimeError as exc:
            raise OSError(f"cannot serve the Foxglove live view on {cfg.host}:{cfg.port}: {exc}") from None
        self.url = f"ws://{cfg.host}:{self.server.port}"
        self._period = 1.0 / cfg.foxglove_rate_hz if cfg.foxglove_rate_hz else 0.0
        # every topic of the log format advertised at once: a client that subscribes as soon as it is told of a
        # channel (Foxglove with a saved layout) gets each from its first message; others come as they are written
        self._channels: dict[str, Callable[[bytes, int, int | None], None]] = {
            t.name: protobuf_channel(t.name, t.message, self.context).base.log for t in TOPICS}
        self._due: dict[str, float] = {}
        self._tick: dict[str, int] = {}
        recorder.add_tap(self.tap)

    def tap(self, topic: str, message: Message, t_ns: int) -> None:
        # a tick's messages share their log time (three joints, a batch of F/T records): all or none of them
        if self._period and self._tick.get(topic) != t_ns:
            now = time.monotonic()
            if now < self._due.get(topic, 0.0):
                return
            self._due[topic], self._tick[topic] = now + self._period, t_ns
        log_to = self._channels.get(topic)
        if log_to is None:
            log_to = self._channels[topic] = protobuf_channel(topic, type(message), self.context).base.log
        log_to(message.SerializeToString(), t_ns, None)

    def stop(self) -> None:
        self.server.stop()


class RerunLive(LiveView):
    """The replay's entities, live."""

    def __init__(self, cfg: LiveConfig, recorder: Recorder) -> None:
        import rerun as rr

        self.cfg = cfg
        # The viewer's servers are the rerun executable's, on loopback: the SDK's own serve_grpc and
        # serve_web_viewer bind 0.0.0.0 with no option to choose (rerun 0.41).
        display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        check_ports(cfg)
        self.viewer = viewer.start_viewer(cfg.host, cfg.grpc_port, None if display else cfg.live_port)
        self.grpc_url = f"rerun+http://{cfg.host}:{cfg.grpc_port}/proxy"
        self.url = self.grpc_url if display else viewer.web_viewer_url(cfg.host, cfg.live_port, cfg.grpc_port)
        self.rec = rr.RecordingStream("footprobe", recording_id=recorder.path.stem)
        self.rec.connect_grpc(self.grpc_url, default_blueprint=viewer.blueprint())
        self.queue: deque[tuple] = deque(maxlen=cfg.queue_size)
        self.dropped = 0
        self._periods = {"/ft/wrench": 1 / cfg.plot_rate_hz, "/probe/force_command": 1 / cfg.plot_rate_hz,
                         "/drives/state": 1 / cfg.plot_rate_hz, "/tracker/markers": 1 / cfg.rate_hz,
                         "/depth/image": 0.5, "/depth/calibration": 0.5, "/tf": 0.5, "/probe/events": 0.0}
        self._due: dict[str, float] = {}
        self._markers: dict[int, tuple[float, float, float, bool]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live:rerun", daemon=True)
        self._thread.start()
        recorder.add_tap(self.tap)

    # -- the recorder's side: cheap, never blocking -------------------------------------------------------
    def tap(self, topic: str, message: Message, t_ns: int) -> None:
        period = self._periods.get(topic)
        if period is None:
            return
        payload: object = message
        if isinstance(message, MarkerSample):  # one message per marker: keep the latest of each, hand them on together
            self._markers[message.marker_id] = (message.x, message.y, message.z, message.visible)
        now = time.monotonic()
        if now < self._due.get(topic, 0.0):
            return
        if topic == "/drives/state":
            payload = dict(zip(message.joint, message.position, strict=True))  # type: ignore[attr-defined]  # DriveStates
            if len(payload) < 3:
                return
        elif topic == "/tracker/markers":
            payload = dict(self._markers)
        self._due[topic] = now + period
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append((topic, payload, t_ns))

    # -- the viewer's side ----------------------------------------------------------------------------------
    def _run(self) -> None:
        """Plots go out as columns every 0.1 s (one call for many rows: rerun's per-call cost is the cost
        here); the 3-D scene at `rate_hz`, latest state only."""
        from rig.kinematics import LegKinematics

        self._kin = LegKinematics()
        self._rows: dict[str, tuple[list[int], list[list[float]]]] = {}
        self._last_q: np.ndarray | None = None
        self._foot = np.zeros(3)
        next_scene = next_flush = 0.0
        while True:
            try:
                topic, payload, t_ns = self.queue.popleft()
            except IndexError:
                if self._stop.is_set():
                    break
                time.sleep(0.005)
                topic = ""
            now = time.monotonic()
            try:
                if topic:
                    # the leg's scene at rate_hz out of the plots' faster drive states; the markers come at
                    # rate_hz already (tap): each is drawn (sharing the leg's schedule, they were drawn only when
                    # they came first after it, and under load not once in a session)
                    scene = topic == "/tracker/markers" or (topic == "/drives/state" and now >= next_scene)
                    self._handle(topic, payload, t_ns, scene)
                    if scene and topic == "/drives/state":
                        next_scene = now + 1.0 / self.cfg.rate_hz
                if now >= next_flush:
                    self._flush()
                    next_flush = now + 0.1
            except Exception as exc:  # a viewer problem must never end the session
                log.warning("live view: %s", exc)
        with contextlib.suppress(Exception):
            self._flush()

    def _row(self, path: str, t_ns: int, values: list[float]) -> None:
        times, rows = self._rows.setdefault(path, ([], []))
        times.append(t_ns)
        rows.append(values)

    def _flush(self) -> None:
        import rerun as rr


        rows, self._rows = self._rows, {}
        for path, (times, values) in rows.items():
            stamps = rr.TimeColumn(viewer.TIMELINE, timestamp=np.array(times, "datetime64[ns]"))
            self.rec.send_columns(path, indexes=[stamps], columns=rr.Scalars.columns(scalars=np.array(values)))

    def _handle(self, topic: str, msg: Any, t_ns: int, scene: bool) -> None:  # a message, or the rig state
        import rerun as rr

        from contract.leg import FOOT_RADIUS, JOINTS, chain_points

        rec, kin = self.rec, self._kin
        if topic == "/ft/wrench":
            f_sensor = np.array([msg.fx, msg.fy, msg.fz])
            self._row("/plots/force", t_ns, f_sensor.tolist())
            if self._last_q is not None:
                f = kin.contact_force(self._last_q, f_sensor)
                self._row("/plots/contact/measured", t_ns, f.tolist())
                self._contact = f
        elif topic == "/probe/force_command":
            self._row("/plots/contact/command", t_ns, [msg.fx, msg.fy, msg.fz])
        elif topic == "/drives/state":
            q = np.array([msg[j] for j in JOINTS])
            for j, v in zip(JOINTS, q.tolist(), strict=True):
                self._row(f"/plots/joints/{j}/position", t_ns, [v])
            self._last_q = q
            if scene:
                pts = chain_points(q)
                self._foot = pts[-1]
                rec.set_time(viewer.TIMELINE, timestamp=np.datetime64(t_ns, "ns"))
                rec.log("/world/leg/links", rr.LineStrips3D([pts], radii=[0.006], colors=[(90, 120, 200)]))
                rec.log("/world/leg/foot", rr.Points3D([pts[-1]], radii=[FOOT_RADIUS], colors=[(40, 40, 40)]))
                f = getattr(self, "_contact", np.zeros(3))
                rec.log("/world/leg/contact_force", rr.Arrows3D(origins=[self._foot - [0, 0, FOOT_RADIUS]],
                                                                vectors=[f * viewer.FORCE_SCALE_M_PER_N],
                                                                colors=[(220, 60, 60)]))
        elif topic == "/tracker/markers":
            if scene:
                rec.set_time(viewer.TIMELINE, timestamp=np.datetime64(t_ns, "ns"))
                seen = [p[:3] for p in msg.values() if p[3]]
                rec.log("/world/tracker/markers", rr.Points3D(seen, radii=[0.003], colors=[(250, 200, 0)]))
        else:
            rec.set_time(viewer.TIMELINE, timestamp=np.datetime64(t_ns, "ns"))
            self._log_other(topic, msg)

    def _log_other(self, topic: str, msg: Any) -> None:
        import rerun as rr

        rec = self.rec
        if topic == "/probe/events":
            rec.log("/events", rr.TextLog(_event_text(msg)))
        elif topic == "/depth/image":
            depth = np.frombuffer(msg.data, dtype="<u2").reshape(msg.height, msg.width)
            rec.log("/world/depth_camera/depth", rr.DepthImage(depth, meter=1000.0, point_fill_ratio=0.3))
        elif topic == "/depth/calibration":
            rec.log("/world/depth_camera", rr.Pinhole(image_from_camera=np.reshape(msg.K, (3, 3)),
                                                      resolution=[msg.width, msg.height],
                                                      camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.1))
        elif topic == "/tf":
            for tf in msg.transforms:
                if tf.child_frame_id == CAMERA_FRAME:
                    r, p = tf.rotation, tf.translation
                    rec.log("/world/depth_camera", rr.Transform3D(translation=[p.x, p.y, p.z],
                                                                  quaternion=rr.Quaternion(xyzw=[r.x, r.y, r.z, r.w])))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        with contextlib.suppress(Exception):
            self.rec.flush()
        if self.dropped:
            log.info("live view: %d updates dropped for a slow viewer", self.dropped)
        self.rec.disconnect()
        if self.viewer.poll() is None:
            self.viewer.terminate()
            try:
                self.viewer.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.viewer.kill()


def _event_text(ev: ProbeEvent) -> str:
    from logformat.messages.probe_pb2 import ProbeEvent, ProbeOutcome, ProbePhase

    kind = ProbeEvent.Kind.Name(ev.kind)
    text = f"probe {ev.probe_id} {ev.foothold_id}: {kind.lower()} {ProbePhase.Name(ev.phase).lower()}"
    if ev.kind in (ProbeEvent.RESULT, ProbeEvent.ABORT):
        text += f", {ProbeOutcome.Name(ev.outcome).lower()}, μ_F {ev.mu_f:.3f}"
    return text + (f" ({ev.reason})" if ev.reason else "")


def open_live(cfg: LiveConfig, recorder: Recorder) -> LiveView:
    view: LiveView = FoxgloveLive(cfg, recorder) if cfg.kind == "foxglove" else RerunLive(cfg, recorder)
    print(f"live view ({cfg.kind}): {view.url}", file=sys.stderr, flush=True)
    return view


@contextlib.contextmanager
def live_view(cfg: LiveConfig | None, recorder: Recorder) -> Iterator[LiveView | None]:
    """The live view for the length of a session (none without a config); it stops with the session."""
    if cfg is None:
        yield None
        return
    view = open_live(cfg, recorder)
    try:
        yield view
    finally:
        view.stop()
