"""`footprobe info`: what a log holds, for people and for scripts."""

from __future__ import annotations

import json
import os

from logformat.reader import Log


def log_info(path: str | os.PathLike[str]) -> dict:
    with Log.open(path) as log:
        metadata = log.metadata()
        config = metadata.get("footprobe.config", {})
        mode = _mode(config)
        if "json" in config:  # the full config is in the attachment; keep the summary readable
            metadata["footprobe.config"] = {"model": config.get("model", ""), "summary": _config_summary(config)}
        return {
            "path": str(path),
            "duration_s": round(log.duration_s, 6),
            "start_ns": log.start_ns,
            "end_ns": log.end_ns,
            "mode": mode,
            "topics": [
                {"topic": t.topic, "schema": t.schema, "count": t.count, "rate_hz": round(t.rate_hz, 3)}
                for t in log.topics.values()
            ],
            "metadata": metadata,
            "attachments": log.attachment_names(),
        }


def _mode(config: dict[str, str]) -> str | None:
    """The rig's mode (hardware, twin, sim); logs written before modes existed say virtual or real per device."""
    try:
        data = json.loads(config.get("json", "null"))
    except json.JSONDecodeError:
        return None
    return data.get("mode") if isinstance(data, dict) else None


def _config_summary(config: dict[str, str]) -> str:
    try:
        data = json.loads(config["json"])
    except (KeyError, json.JSONDecodeError):
        return "unreadable"
    if not isinstance(data, dict):
        return str(data)[:200]
    parts = []
    for key, value in data.items():
        if isinstance(value, dict):
            kind = value.get("kind") or value.get("interface") or value.get("name")
            parts.append(f"{key}={kind}" if kind else f"{key}={{...}}")
        elif not isinstance(value, list):
            parts.append(f"{key}={value}")
    return ", ".join(parts)


def format_info(info: dict) -> str:
    mode = f", rig mode {info['mode']}" if info.get("mode") else ""
    lines = [f"{info['path']}: {info['duration_s']:.3f} s, {len(info['topics'])} topics{mode}"]
    width = max((len(t["topic"]) for t in info["topics"]), default=5)
    swidth = max((len(t["schema"]) for t in info["topics"]), default=6)
    lines.append(f"  {'topic':<{width}}  {'schema':<{swidth}}  {'count':>9}  {'rate Hz':>9}")
    for t in info["topics"]:
        lines.append(f"  {t['topic']:<{width}}  {t['schema']:<{swidth}}  {t['count']:>9}  {t['rate_hz']:>9.2f}")
    for name, data in info["metadata"].items():
        text = ", ".join(f"{k}={v}" for k, v in data.items())
        lines.append(f"  metadata {name}: {text}")
    if info["attachments"]:
        lines.append(f"  attachments: {', '.join(info['attachments'])}")
    return "\n".join(lines)
