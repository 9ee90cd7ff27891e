"""The one output policy of every command that writes a file.

- every input is validated before an output is opened (the commands do that; these helpers never open early);
- an output that is the same file as an input is refused, by device and inode (hard links, symlinks,
  ``./x`` against ``x``), whatever ``--force`` says;
- an existing output is refused unless ``force``;
- the data goes to a temporary file beside the target, renamed into place only once it is complete: a failed
  write leaves neither a partial file at the target nor a deleted path;
- the path reported is the path written.

A recording (an MCAP log) is the one exception to "a failed write leaves nothing": what was recorded is data.
It is written to ``NAME.partial`` and renamed once the log is closed; a process killed mid-session leaves
``NAME.partial``, which ``footprobe recover`` turns into an indexed log.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PathLike = str | os.PathLike[str]


class OutputError(ValueError):
    """An output the policy refuses; the message names the path and what to do."""


def same_file(a: PathLike, b: PathLike) -> bool:
    """True when both paths name one existing file (device and inode)."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except OSError:
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def check_output(path: PathLike, inputs: Iterable[PathLike] = (), force: bool = False) -> Path:
    """The output path if the policy allows writing it; OutputError otherwise. Opens nothing."""
    path = Path(path)
    for source in inputs:
        if same_file(path, source):
            raise OutputError(f"{path} is the input {source}: write the output somewhere else")
    if path.is_dir():
        raise OutputError(f"{path} is a folder; give a file name")
    if path.exists() or path.is_symlink():
        if not force:
            raise OutputError(f"{path} exists; pass --force to replace it, or choose another output")
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise OutputError(f"{path} is not a regular file; it is never replaced")
    _check_parent(path)
    return path


def _check_parent(path: Path) -> None:
    """The output's folder is made at write time; what exists above it must be a folder."""
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: {parent} is not a folder")


def publish(tmp: Path, path: Path, force: bool) -> None:
    """Move a complete temporary file into place. Without force, a file that appeared meanwhile is kept."""
    if force:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # atomic and never clobbers, unlike rename
    except FileExistsError:
        raise OutputError(f"{path} appeared while writing; the result is kept in {tmp}") from None
    except OSError:  # file systems without hard links
        if path.exists():
            raise OutputError(f"{path} appeared while writing; the result is kept in {tmp}") from None
        os.replace(tmp, path)
        return
    tmp.unlink()


@contextmanager
def atomic_output(path: PathLike, inputs: Iterable[PathLike] = (), force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside `path` to write; on success it becomes `path`, on failure it is removed.

    >>> with atomic_output("labels.parquet", inputs=[log], force=args.force) as tmp:
    ...     table.to_parquet(tmp)
    """
    path = check_output(path, inputs, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        # mkstemp makes the file private (0600); results are shared as open() would make them: 0666 less the umask
        os.chmod(tmp, 0o666 & ~current_umask())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    publish(tmp, path, force)


def check_folder(path: PathLike, marker: str, inputs: Iterable[PathLike] = (), force: bool = False) -> Path:
    """check_output for a folder output (see atomic_folder): the path if the policy allows it. Opens nothing."""
    path = Path(path)
    for source in inputs:
        if Path(source).resolve().is_relative_to(path.resolve()):
            raise OutputError(f"{source} is inside the output {path}: write the output somewhere else")
    if path.exists() or path.is_symlink():
        if not force:
            raise OutputError(f"{path} exists; pass --force to replace it, or choose another output")
        if not path.is_dir() or path.is_symlink() or not (path / marker).is_file():
            raise OutputError(f"{path} is not a folder this command wrote (no {marker}); it is never replaced")
    _check_parent(path)
    return path


@contextmanager
def atomic_folder(path: PathLike, marker: str, inputs: Iterable[PathLike] = (), force: bool = False) -> Iterator[Path]:
    """atomic_output for an output that is a folder (a rosbag2 bag): yield a fresh, not yet existing path of the
    same name inside a temporary folder beside `path`; on success it is moved into place. An existing `path` is
    replaced only with `force` and only if it holds `marker` (what the command writes, e.g. metadata.yaml): a
    folder of anything else is never deleted. An input inside the output folder is refused."""
    import shutil

    path = check_folder(path, marker, inputs, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield work / path.name
        replaced = work / ".replaced"
        if path.exists():
            os.rename(path, replaced)
        try:
            os.rename(work / path.name, path)
        except OSError:
            if replaced.exists():
                os.rename(replaced, path)  # the old bag stays as it was
            raise
    finally:
        shutil.rmtree(work, ignore_errors=True)


def current_umask() -> int:
    """The process's umask (read by setting it and back: POSIX has no other way)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def partial_path(path: PathLike) -> Path:
    """Where a recording is written until it is closed."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def check_recording(path: PathLike, force: bool = False, inputs: Iterable[PathLike] = ()) -> Path:
    """check_output for a log, plus: an earlier killed session's NAME.partial is never overwritten."""
    path = check_output(path, inputs, force)
    partial = partial_path(path)
    if partial.exists():
        if being_written(partial):
            raise OutputError(f"{partial} is being written by another session: wait until it has finished, or "
                              "choose another output")
        raise OutputError(f"{partial} exists, left by a session that did not finish: save it with "
                          f"`footprobe recover {partial} -o FIXED.mcap`, or remove it")
    return path


def hold_writing_lock(path: PathLike) -> IO[bytes] | None:
    """An exclusive advisory lock (flock) on a file being written, held while the returned file is open, so
    that another process can tell a live recording from one left behind. None where there is no flock."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        return None
    f = open(path, "rb")  # noqa: SIM115 - held open for the life of the recording
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise
    return f


def being_written(path: PathLike) -> bool:
    """Whether a process holds the writing lock of `path` (see hold_writing_lock)."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        with open(path, "rb") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
    except OSError:
        return False
    return False


def npz_path(path: PathLike) -> Path:
    """numpy's own rule made visible: an .npz output without the suffix gets it (`-o out` writes out.npz)."""
    path = Path(path)
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def save_figure(fig: Figure, png: PathLike, inputs: Iterable[PathLike] = (), force: bool = False) -> Path:
    """A matplotlib figure written whole or not at all, then closed."""
    import matplotlib.pyplot as plt

    try:
        with atomic_output(png, inputs, force) as tmp:
            fig.savefig(tmp, format=Path(png).suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return Path(png)


def write_text(path: PathLike, text: str, inputs: Iterable[PathLike] = (), force: bool = False) -> Path:
    with atomic_output(path, inputs, force) as tmp:
        tmp.write_text(text)
    return Path(path)


def json_ready(v: Any) -> Any:
    """A report as JSON can hold it: NaN and infinities as None (JSON has neither), numpy scalars as numbers,
    tuples as lists."""
    import math

    if isinstance(v, dict):
        return {k: json_ready(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_ready(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, str | bytes):  # a numpy scalar
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def to_json(value: object, indent: int | None = 2) -> str:
    """JSON text of a report (see json_ready)."""
    import json

    return json.dumps(json_ready(value), indent=indent, allow_nan=False, default=lambda v: None)
