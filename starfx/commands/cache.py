"""``starfx cache ls|du|verify|prune|gc``: look after the cache of node outputs."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from starfx.commands import options
from starfx.engine.store.cache import IN_USE_SECONDS, Cache, default_cache_root
from starfx.engine.store.entries import Entry
from starfx.errors import EXIT_OK, EXIT_PAIR_FAILED, ConfigError

_DAY_SECONDS = 86400.0


EXAMPLES = """examples:
  starfx cache ls                  entries, least recently used first
  starfx cache du                  bytes by node, by pair and in all
  starfx cache verify --discard    check every file, remove the damaged entries
  starfx cache prune --max-size 2G --keep-days 30 --dry-run"""

SUBCOMMANDS = {
    "ls": "list the entries, least recently used first",
    "du": "bytes by node, by the pair each entry was made for, and in all",
    "verify": "check every entry's files against their checksums",
    "prune": "remove entries unused for --keep-days, then the oldest down to --max-size",
    "gc": "remove least recently used entries down to --max-size (prune --max-size)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    commands = parser.add_subparsers(
        dest="cache_command", required=True, parser_class=options.Parser
    )
    for name, help_text in SUBCOMMANDS.items():
        sub = commands.add_parser(name, help=help_text, epilog=EXAMPLES)
        options.add_cache_option(sub)
        if name in ("ls", "du"):
            sub.add_argument("--json", action="store_true", help="the same as JSON")
        if name == "verify":
            sub.add_argument("--discard", action="store_true", help="remove damaged entries")
        if name in ("gc", "prune"):
            sub.add_argument(
                "--max-size",
                required=name == "gc",
                type=_size_bytes,
                metavar="SIZE",
                help="e.g. 500M, 2G: the least recently used go first",
            )
        if name == "prune":
            sub.add_argument(
                "--keep-days",
                type=_days,
                metavar="N",
                help="remove the entries not used in the last N days",
            )
            sub.add_argument(
                "--dry-run", action="store_true", help="say what would be removed; remove nothing"
            )


def main(args: argparse.Namespace) -> int:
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
            print(_entry_line(row))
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
    if args.cache_command == "du":
        return _usage(cache, args.json)
    if args.cache_command == "gc":
        return _prune(cache, args.max_size, None, dry_run=False)
    if args.max_size is None and args.keep_days is None:
        raise ConfigError("cache prune: give --max-size SIZE, --keep-days N or both")
    return _prune(cache, args.max_size, args.keep_days, args.dry_run)


def _usage(cache: Cache, as_json: bool) -> int:
    """``cache du``: the bytes of the entries by node, by the pair each was made for, and in
    all, from their records. Exit 1 when part of the cache could not be listed."""
    rows = [_entry_row(entry) for entry in cache.entries()]
    by_node: dict[str, dict[str, int]] = {}
    by_pair: dict[str, dict[str, int]] = {}
    for row in rows:
        for table, name in ((by_node, f"{row['node']} ({row['impl']})"), (by_pair, row["pair"])):
            counted = table.setdefault(str(name or "-"), {"entries": 0, "bytes": 0})
            counted["entries"] += 1
            counted["bytes"] += row["bytes"]
    total = sum(row["bytes"] for row in rows)
    broken = cache.broken_entries()
    unlisted = [(path, why) for path, why in broken if why.startswith("cannot be listed")]
    if as_json:
        document = {
            "cache": str(cache.root),
            "nodes": by_node,
            "pairs": by_pair,
            "entries": len(rows),
            "bytes": total,
            "not_entries": [{"path": str(path), "why": why} for path, why in broken],
        }
        print(json.dumps(document, indent=1))
    else:
        tables = (("node (implementation)", by_node), ("pair it was made for", by_pair))
        width = max(len(name) for title, table in tables for name in (title, *table))
        for title, table in tables if rows else ():
            print(f"{title:{width}}  {'entries':>7}  {'size':>9}")
            for name, counted in sorted(table.items(), key=lambda item: -item[1]["bytes"]):
                print(f"{name:{width}}  {counted['entries']:>7}  {_human(counted['bytes']):>9}")
            print()
        print(f"{'total':{width}}  {len(rows):>7}  {_human(total):>9}  in {cache.root}")
        if len(broken) > len(unlisted):
            print(
                f"starfx: {len(broken) - len(unlisted)} things in the cache are no entry"
                " (not counted; starfx cache verify lists them)",
                file=sys.stderr,
            )
    for path, why in unlisted:
        print(f"starfx: error: {path}: {why}; its entries are not counted", file=sys.stderr)
    return EXIT_PAIR_FAILED if unlisted else EXIT_OK


def _prune(cache: Cache, max_bytes: int | None, keep_days: float | None, dry_run: bool) -> int:
    """Remove (``dry_run``: list) the entries unused for ``keep_days``, then the least recently
    used down to ``max_bytes``; one line per entry on stdout, the sums on stderr."""
    max_age = None if keep_days is None else keep_days * _DAY_SECONDS
    pruned = cache.prune(max_bytes, max_age, dry_run)
    verb = "would remove" if dry_run else "removed"
    for entry in pruned.removed:
        print(f"{verb} {_entry_line(_entry_row(entry))}")
    print(
        f"starfx: {verb} {len(pruned.removed)} entries, {_human(pruned.freed_bytes)};"
        f" {pruned.left_entries} entries, {_human(pruned.left_bytes)} left in {cache.root}",
        file=sys.stderr,
    )
    if pruned.in_use:
        in_use_bytes = sum(entry.size_bytes for entry in pruned.in_use)
        print(
            f"starfx: kept {len(pruned.in_use)} entries ({_human(in_use_bytes)}) used in the last"
            f" {IN_USE_SECONDS / 60:.0f} minutes or locked: a run may be reading them",
            file=sys.stderr,
        )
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


def _entry_line(row: dict[str, Any]) -> str:
    used = time.strftime("%Y-%m-%d %H:%M", time.localtime(row["used"]))
    node = f"{row['node']} ({row['impl']})"
    made_for = f"  pair {row['pair']}" if row["pair"] else ""
    return f"{row['key'][:16]}  {used}  {_human(row['bytes']):>9}  {node}{made_for}"


def _human(size_bytes: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if size_bytes < 1024 or unit == "GB":
            return f"{size_bytes:.0f} {unit}" if unit == "B" else f"{size_bytes:.1f} {unit}"
        size_bytes /= 1024
    return ""


def _size_bytes(text: str) -> int:
    """``500M``, ``20G``, ``1.5GB``, ``123`` (bytes) as a number of bytes."""
    units = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
    number = text.strip().upper().removesuffix("B").removesuffix("I")
    unit = number[-1:] if number[-1:] in units else ""
    try:
        value = float(number[: len(number) - len(unit)]) * units[unit]
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):  # "inf", "-5G": no size
        raise argparse.ArgumentTypeError(f"{text!r} is not a size like 500M or 20G")
    return int(value)


def _days(text: str) -> float:
    """A number of days, 0 or more (``cache prune --keep-days``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of days, 0 or more")
    return value
