"""The campaigns' engine: Dask's distributed, on an embedded `LocalCluster` (one worker process per core) or on a
running scheduler (`--scheduler tcp://HOST:8786`), checked in seconds before it is used; its worker processes die
with the process that started them.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from distributed.diagnostics.plugin import NannyPlugin, WorkerPlugin

if TYPE_CHECKING:
    from distributed import Nanny, Worker



SCHEDULER_TIMEOUT_S = 5.0
MAX_HANDSHAKE_BYTES = 1 << 20  # a scheduler's handshake is a few hundred bytes


def check_scheduler(address: str, timeout_s: float = SCHEDULER_TIMEOUT_S) -> None:
    """One line, within `timeout_s`, unless `address` answers as a Dask scheduler does: on connection it sends
    its handshake first (a length-prefixed frame that decodes to its settings). Dask's own client would wait
    minutes on a silent peer, and take an HTTP server's reply for a frame length of exabytes."""
    from urllib.parse import urlsplit

    from distributed.protocol.core import loads
    from distributed.protocol.utils import unpack_frames

    url = urlsplit(address)
    if url.scheme != "tcp" or not url.hostname or not url.port:
        raise ValueError(f"--scheduler {address}: give the scheduler as tcp://HOST:PORT")
    deadline = time.monotonic() + timeout_s
    body = None
    try:
        with socket.create_connection((url.hostname, url.port), timeout=timeout_s) as sock:
            (size,) = struct.unpack("Q", _receive(sock, 8, deadline))
            if 0 < size <= MAX_HANDSHAKE_BYTES:
                body = _receive(sock, size, deadline)
    except TimeoutError:
        raise ValueError(f"--scheduler {address}: no Dask handshake within {timeout_s:g} s; is it a Dask "
                         "scheduler?") from None
    except EOFError as exc:
        raise ValueError(f"--scheduler {address} is not a Dask scheduler: {exc}") from None
    except OSError as exc:
        raise ValueError(f"--scheduler {address}: cannot connect ({exc.strerror or exc})") from None
    if body is None:
        raise ValueError(f"--scheduler {address} is not a Dask scheduler: its first frame claims {size} bytes")
    try:
        info = loads(unpack_frames(body))
    except Exception:  # whatever the bytes were, they were not a handshake: any decoder error says so
        info = None
    if not isinstance(info, dict) or "compression" not in info:
        raise ValueError(f"--scheduler {address} is not a Dask scheduler: its handshake has no settings")


def _receive(sock: socket.socket, n: int, deadline: float) -> bytes:
    data = bytearray()
    while len(data) < n:
        sock.settimeout(max(deadline - time.monotonic(), 1e-3))
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise EOFError(f"the peer closed after {len(data)} of {n} bytes")
        data += chunk
    return bytes(data)


@contextlib.contextmanager
def engine(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client: on a running scheduler, or on an embedded LocalCluster of worker processes (one per core,
    each single-threaded: a session holds the GIL), its dashboard on 127.0.0.1 only."""
    from distributed import Client, LocalCluster

    # Dask's own lines (a failed task's traceback, its shutdown chatter) stay out of a command's output: the
    # command reports what failed in its one line. Set after the import, which configures these loggers; -v
    # (the root logger at DEBUG) keeps them.
    logging.getLogger("distributed").setLevel(
        logging.INFO if logging.getLogger().getEffectiveLevel() <= logging.DEBUG else logging.CRITICAL)
    if scheduler is not None:
        check_scheduler(scheduler)
        with Client(scheduler, timeout=SCHEDULER_TIMEOUT_S) as client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:  # a failed task is footprobe's one line, not the workers' tracebacks
        # nannies and workers go when the driver does, even by SIGKILL (else they outlive it for a minute)
        client.register_plugin(_NannyDiesWithParent(), name="footprobe-nanny-dies-with-parent")
        client.register_plugin(_WorkerDiesWithParent(), name="footprobe-worker-dies-with-parent")
        if client.dashboard_link:
            print(f"dask dashboard: {client.dashboard_link}", file=sys.stderr, flush=True)
        yield client


class _NannyDiesWithParent(NannyPlugin):
    idempotent = True

    def setup(self, nanny: Nanny) -> None:
        from contract.viewer import die_with_parent

        die_with_parent()  # the nanny's parent is the driver


class _WorkerDiesWithParent(WorkerPlugin):
    idempotent = True

    def setup(self, worker: Worker) -> None:
        from contract.viewer import die_with_parent

        die_with_parent()  # the worker's parent is its nanny
        if threading.current_thread() is threading.main_thread():
            # a terminal's Ctrl-C reaches the whole process group: the driver stops the sessions between probes,
            # a worker that took the signal itself would die with its session's log open
            signal.signal(signal.SIGINT, signal.SIG_IGN)
