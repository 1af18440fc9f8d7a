"""``uwarm bag``: the bag tools rosbag2 users expect, without ROS.

    uwarm bag info BAG [--json]
    uwarm bag recover BAG [--out PATH] [--force] [--compression zstd|lz4|none]

BAG is a run directory (rosbag2 layout: metadata.yaml and the .mcap files) or one .mcap file.

* ``info`` (:mod:`uwarm_tools.bag.info`): files, size, compression, state, duration, start and
  end, and per topic the type, count, mean rate and offered QoS. Exit 0 for a complete bag,
  1 for a damaged one (still described, by a scan up to the damage), 2 for a path that is not a bag.
* ``recover`` (:mod:`uwarm_tools.bag.recover`): a crashed bag rewritten whole into
  ``<stem>-recovered.mcap`` / ``<dir>-recovered/`` (or ``--out``); prints the messages recovered
  per topic and the bytes lost. Exit 0 when written, 2 for bad input or an output that exists.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .common import COMPRESSIONS, BagError

EXIT_OK, EXIT_DAMAGED, EXIT_ERROR = 0, 1, 2
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a command killed by it


def _info(ns: argparse.Namespace) -> int:
    from .info import bag_info, format_info

    info = bag_info(ns.bag)
    if ns.json:
        print(json.dumps(info.as_dict(), indent=2))
    else:
        sys.stdout.write(format_info(info))
    return EXIT_DAMAGED if info.damaged else EXIT_OK


def _recover(ns: argparse.Namespace) -> int:
    from .recover import format_recovery, recover_bag

    result = recover_bag(ns.bag, ns.out, force=ns.force, compression=ns.compression)
    sys.stdout.write(format_recovery(result))
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwarm bag", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True)
    p = sub.add_parser("info", help="what a bag holds, as `ros2 bag info` shows it")
    p.add_argument("bag", type=Path, metavar="BAG", help="a run directory or a .mcap file")
    p.add_argument("--json", action="store_true", help="the same facts as JSON")
    p.set_defaults(func=_info)
    p = sub.add_parser("recover", help="rewrite a crashed bag into complete MCAP files (summary and index)")
    p.add_argument("bag", type=Path, metavar="BAG", help="a run directory or a .mcap file (never written)")
    p.add_argument("--out", type=Path, default=None,
                   help="output file (for a .mcap) or directory (for a run directory); "
                        "default <stem>-recovered.mcap or <dir>-recovered beside the input")
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.add_argument("--compression", choices=sorted(COMPRESSIONS), default=None,
                   help="chunk compression of the output (default: the input's)")
    p.set_defaults(func=_recover)
    ns = parser.parse_args(argv)
    try:
        code = int(ns.func(ns))
        sys.stdout.flush()  # a closed pipe fails here, not in the interpreter's final flush
        return code
    except BrokenPipeError:  # `uwarm bag info BAG | head`: the reader left; no traceback (as uwarm report)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except BagError as exc:
        print(f"uwarm bag {ns.action}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:  # unreadable input, unwritable output
        print(f"uwarm bag {ns.action}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
