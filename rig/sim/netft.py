"""The twin's Net F/T box: answers RDT requests on UDP, streams records of the simulated gauge and serves the
calibration XML, as `rig.forcetorque.rdt.NetFTClient` reads a real one."""

from __future__ import annotations

import http.server
import logging
import socket
import threading

import numpy as np

from rig.forcetorque.config import ForceTorqueConfig
from rig.forcetorque.rdt import (
    CALIBRATION_PATH,
    CMD_SET_BIAS,
    CMD_START_REALTIME,
    CMD_STOP,
    RdtError,
    RdtRecord,
    calibration_xml,
    decode_request,
    encode_record,
)
from rig.sim.gauge import GaugeModel

log = logging.getLogger(__name__)


class NetFTEmulator:
    """The twin's Net F/T: answers RDT requests on UDP and streams records of the simulated gauge."""

    def __init__(self, cfg: ForceTorqueConfig, seed: int = 0, gauge: GaugeModel | None = None) -> None:
        self.cfg = cfg
        self.gauge = gauge or GaugeModel(cfg, seed)  # the twin hands in its bench's, shared with sim mode
        self.rng = self.gauge.rng
        # no SO_REUSEADDR: on UDP it would let a second twin bind the same port and split the clients
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((cfg.host, cfg.port))
        except OSError as exc:
            self.sock.close()
            raise OSError(f"F/T port {cfg.host}:{cfg.port} is taken ({exc.strerror}): another twin or Net F/T "
                          "emulator is running there; stop it or choose [forcetorque] port") from None
        self.sock.setblocking(False)
        try:
            self.http = _calibration_server(cfg)
        except OSError as exc:
            self.sock.close()
            raise OSError(f"F/T web port {cfg.host}:{cfg.http_port} is taken ({exc.strerror}): choose [forcetorque] "
                          "http_port") from None
        self.client: tuple[str, int] | None = None
        self.rdt_sequence = 0
        self.drop_probability = 0.0  # fault injection: UDP loss
        self.sent = 0

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def close(self) -> None:
        self.sock.close()
        self.http.shutdown()
        self.http.server_close()

    def poll_requests(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(64)
            except BlockingIOError:
                return
            try:
                command, _ = decode_request(data)
            except RdtError as exc:
                log.warning("F/T emulator: %s", exc)
                continue
            if command == CMD_START_REALTIME:
                self.client = addr
            elif command == CMD_STOP and addr == self.client:
                self.client = None
            elif command == CMD_SET_BIAS:
                self.gauge.device_bias = self.gauge.last_raw.copy()

    def emit(self, wrench: np.ndarray) -> None:
        """One sensor sample (force, then torque): noise, offset, saturation, quantisation to counts, sent if
        streaming."""
        ft_sequence, status, counts = self.gauge.sample(wrench)
        if self.client is None:
            return
        self.rdt_sequence += 1
        if self.drop_probability and self.rng.random() < self.drop_probability:
            return
        record = RdtRecord(self.rdt_sequence, ft_sequence, status, tuple(counts))  # type: ignore[arg-type]  # six counts, which tuple() cannot say
        self.sock.sendto(encode_record(record), self.client)
        self.sent += 1


def _calibration_server(cfg: ForceTorqueConfig) -> http.server.ThreadingHTTPServer:
    """The twin's Net F/T web server: the calibration XML, on a daemon thread that ends with the twin."""
    body = calibration_xml(*cfg.gauge_counts)

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            found = self.path.split("?")[0] == CALIBRATION_PATH
            self.send_response(200 if found else 404)
            self.send_header("Content-Type", "text/xml")
            self.end_headers()
            if found:
                self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer((cfg.host, cfg.http_port), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True, name="netft-http").start()
    return server
