"""``starfx cache ls|verify|gc``: look after the cache of node outputs."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from starfx.engine.cache import Cache, Entry, default_cache_root
from starfx.errors import EXIT_OK, EXIT_PAIR_FAILED


def cache(args: argparse.Namespace) -> int:
    cache = Cache(default_cache_root(args.cache))
    if args.cache_command == "ls":
        rows = [_entry_row(entry) for entry in cache.entries()]
        rows.sort(key=lambda row: row["used"])
        total = sum(row["bytes"] for row in rows)
        if args.json:
            document = {"cache": str(cache.root), "entries": rows, "bytes": total}
            print(json.dumps(document, indent=1))
            return EXIT_OK
        for row in rows:
            used = time.strftime("%Y-%m-%d %H:%M", time.localtime(row["used"]))
            node = f"{row['node']} ({row['impl']})"
            made_for = f"  pair {row['pair']}" if row["pair"] else ""
            print(f"{row['key'][:16]}  {used}  {_human(row['bytes']):>9}  {node}{made_for}")
        print(f"{len(rows)} entries, {_human(total)} in {cache.root}")
        return EXIT_OK
    if args.cache_command == "verify":
        damaged = 0
        for entry in cache.entries():
            for problem in entry.problems():
                damaged += 1
                print(f"{entry.key[:16]} {entry.record.get('node', '?')}: {problem}")
                if args.discard:
                    cache.remove(entry.directory)  # where it is, its key's folder or not
        for path, why in cache.broken_entries():
            damaged += 1
            print(f"{path.name[:16]}: {why}")
            if args.discard:
                cache.remove(path)
        action = "discarded" if args.discard else "will be recomputed when next needed"
        print(f"starfx: {damaged} damaged" + (f", {action}" if damaged else ""), file=sys.stderr)
        return EXIT_PAIR_FAILED if damaged and not args.discard else EXIT_OK
    removed = cache.collect_garbage(args.max_size)
    freed = sum(entry.size_bytes for entry in removed)
    print(f"starfx: removed {len(removed)} entries, {_human(freed)}", file=sys.stderr)
    return EXIT_OK


def _entry_row(entry: Entry) -> dict[str, Any]:
    """What ``cache ls`` says of an entry; ``pair``: the pair it was first made for."""
    return {
        "key": entry.key,
        "node": entry.record.get("node", "?"),
        "impl": entry.record.get("impl", "?"),
        "pair": entry.record.get("pair"),
        "used": entry.last_used,
        "bytes": entry.size_bytes,
    }


def _human(size_bytes: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if size_bytes < 1024 or unit == "GB":
            return f"{size_bytes:.0f} {unit}" if unit == "B" else f"{size_bytes:.1f} {unit}"
        size_bytes /= 1024
    return ""
