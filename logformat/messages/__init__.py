"""Generated protobuf modules for footprobe.v1 (do not edit; see logformat.codegen)."""
