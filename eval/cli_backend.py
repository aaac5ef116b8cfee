"""The ``--backend`` and ``--address`` options of the commands that run many independent jobs
(``aio generate``, ``aio train --seeds``, ``aio gap selftest``): :mod:`sim.parallel`."""

from __future__ import annotations

import argparse


def add_backend_arguments(p: argparse.ArgumentParser, what: str = "jobs") -> None:
    """Add ``--backend local|ray`` and ``--address ADDR`` to the parser ``p``."""
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help=f"where the {what} run: local (this machine's processes, default) or ray (Ray tasks; "
        'pip install -e ".[ray]"); the results are the same',
    )
    p.add_argument(
        "--address",
        metavar="ADDR",
        default=None,
        help="with --backend ray: join the running cluster at ADDR (auto, host:6379, ray://host:10001); "
        "without it a local Ray instance of --workers CPUs is started; every node must see the output "
        "folder at the same path",
    )
