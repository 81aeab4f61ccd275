"""``starfx tune SHOOT/``: the look of each pair tuned by hand on a local page."""

from __future__ import annotations

import argparse
import ipaddress
import sys

from starfx.commands.run import input_pairs, output_folder, refuse_overwriting_inputs
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.store.cache import Cache, default_cache_root
from starfx.errors import EXIT_OK, ConfigError
from starfx.tune.server import TuneServer
from starfx.tune.session import TuneSession


def tune(args: argparse.Namespace) -> int:
    pipeline = load_pipeline(args.pipeline, args.overrides)
    out_dir = output_folder(args.out.resolve(), dry_run=False)
    pairs, _, _ = input_pairs(args.inputs, out_dir, lone_shots=args.lone_shots)
    refuse_overwriting_inputs(pairs, out_dir)
    session = TuneSession(pairs, pipeline, Cache(default_cache_root(args.cache)), out_dir)
    try:
        server = TuneServer(session, args.host, args.port)
    except OSError as error:
        raise ConfigError(
            f"--host {args.host} --port {args.port}: cannot serve there ({error.strerror});"
            " --port 0 takes any free port"
        ) from None
    if not _loopback(args.host):
        print(
            f"starfx tune: warning: --host {args.host} is reachable from the network: anyone"
            " who can reach this machine and has the URL can tune the shoot and write its"
            " overrides files",
            file=sys.stderr,
        )
    print(
        f"starfx tune: {len(pairs)} pairs, pipeline {pipeline.path.stem}; open {server.url}"
        " (Ctrl-C stops)",
        file=sys.stderr,
        flush=True,
    )
    with server:
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            print("starfx tune: stopped", file=sys.stderr)
    return EXIT_OK


def _loopback(host: str) -> bool:
    """Whether ``host`` is this machine alone (127.0.0.0/8, ::1, localhost), not a network."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # a host name: whatever it resolves to may be reachable
        return False
