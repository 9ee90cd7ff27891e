"""The `footprobe` command and its demo: the one place that knows both sides, the rig (`rig/`) and the analysis
of its logs (`analysis/`). Neither of those imports this package, and the analysis never imports the rig's
devices, twin or recorder (the import contracts in pyproject.toml, checked by `make test`)."""
