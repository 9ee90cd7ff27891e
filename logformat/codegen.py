"""Generate the Python protobuf modules and the ROS 2 `footprobe_msgs` package from `schemas/footprobe/v1` (the
single source of truth).

    python -m logformat.codegen          # rewrite logformat/messages/ and schemas/footprobe_msgs/
    python -m logformat.codegen --check  # exit 1 if the committed code drifted
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from importlib import resources
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCHEMAS = REPO / "schemas"
PACKAGE_DIR = Path("footprobe") / "v1"
OUT = Path(__file__).resolve().parent / "messages"
ROS_PACKAGE = SCHEMAS / "footprobe_msgs"


def proto_files() -> list[Path]:
    return sorted((SCHEMAS / PACKAGE_DIR).glob("*.proto"))


def generate(out_dir: Path) -> dict[str, bytes]:
    """Run protoc (from grpcio-tools) and return {module file name: content}."""
    from grpc_tools import protoc

    include = resources.files("grpc_tools") / "_proto"
    args = [
        "protoc",
        f"-I{SCHEMAS}",
        f"-I{include}",
        f"--python_out={out_dir}",
        f"--pyi_out={out_dir}",
        *[str(p.relative_to(SCHEMAS)) for p in proto_files()],
    ]
    if protoc.main(args) != 0:
        raise RuntimeError(f"protoc failed: {' '.join(args)}")
    gen = out_dir / PACKAGE_DIR
    return {p.name: p.read_bytes() for p in sorted(gen.iterdir()) if p.suffix in (".py", ".pyi")}


def drift() -> list[str]:
    """Names of generated modules that differ from the committed ones."""
    with tempfile.TemporaryDirectory() as tmp:
        fresh = generate(Path(tmp))
    committed = {p.name: p.read_bytes() for p in OUT.glob("*_pb2.py*")}
    names = set(fresh) | set(committed)
    changed = sorted(n for n in names if fresh.get(n) != committed.get(n))
    ros = _ros_package()
    on_disk = {str(p.relative_to(ROS_PACKAGE)): p.read_text() for p in ROS_PACKAGE.rglob("*") if p.is_file()}
    return changed + sorted(f"footprobe_msgs/{n}" for n in set(ros) | set(on_disk) if ros.get(n) != on_disk.get(n))


def _ros_package() -> dict[str, str]:
    from logformat.rosmsg import package_files

    return package_files()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="only report drift")
    args = parser.parse_args(argv)
    if args.check:
        changed = drift()
        for name in changed:
            print(f"drifted: {name}")
        return 1 if changed else 0
    with tempfile.TemporaryDirectory() as tmp:
        fresh = generate(Path(tmp))
    for old in OUT.glob("*_pb2.py*"):
        old.unlink()
    for name, data in fresh.items():
        (OUT / name).write_bytes(data)
    if ROS_PACKAGE.exists():
        for old in ROS_PACKAGE.rglob("*.msg"):
            old.unlink()
    for name, text in _ros_package().items():
        (ROS_PACKAGE / name).parent.mkdir(parents=True, exist_ok=True)
        (ROS_PACKAGE / name).write_text(text)
    print(f"wrote {len(fresh)} files to {OUT} and the footprobe_msgs package to {ROS_PACKAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
