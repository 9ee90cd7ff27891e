"""`footprobe campaign`: many probe sessions on Dask (local by default), resumable, with a manifest."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from footprobe.commands import command
from footprobe.options import add_engine, add_force, add_json


def _campaign_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", nargs="?", help="CAMPAIGN.toml: terrains, frictions, seeds, footholds, protocol, mode")
    p.add_argument("-o", "--output", help="the campaign folder: one log per session and manifest.parquet")
    p.add_argument("--retry-failed", action="store_true", help="rerun the sessions the manifest says failed")
    p.add_argument("--report", metavar="DIR", help="write DIR/report.md (and report.png) from its manifest")
    add_force(p)
    add_engine(p)
    add_json(p)


@command("campaign", "many probe sessions on Dask (local by default), resumable, with a manifest",
         _campaign_arguments)
def _cmd_campaign(args: argparse.Namespace) -> int:
    from footprobe.campaign import MANIFEST, CampaignConfig, run_campaign, write_report

    if args.report:
        print(f"campaign report -> {write_report(Path(args.report), force=args.force)}")
        return 0
    if not args.campaign or not args.output:
        raise ValueError("give CAMPAIGN.toml and -o DIR (or --report DIR)")
    campaign, out = CampaignConfig.load(args.campaign), Path(args.output)
    contents = [p for p in out.iterdir() if p.name != ".campaign.lock"] if out.is_dir() else []
    if out.exists() and (not out.is_dir() or (contents and not (out / MANIFEST).exists())):
        raise ValueError(f"{out} is not a campaign folder (no {MANIFEST}); choose a new or an earlier campaign's -o")
    result = run_campaign(campaign, out, args.workers, args.scheduler, args.retry_failed, progress=not args.json,
                          force=args.force)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(f"{result.sessions} sessions: {result.done} done, {result.failed} failed, {result.skipped} skipped "
              f"(done before) in {result.wall_time_s:.1f} s -> {result.manifest}")
    return 0 if result.failed == 0 else 1
