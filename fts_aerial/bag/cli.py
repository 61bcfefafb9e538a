"""``fts-bag``: look inside a bag, and recover one whose recorder was killed.

Usage::

    fts-bag info BAG [--json]          what ros2 bag info prints, torn bags too
    fts-bag recover BAG [-o OUT]       a finalised rosbag2 bag of every intact message

BAG is an ``.mcap`` file or a bag directory (``metadata.yaml`` and its files, or a run
directory holding ``.mcap`` files). A bad bag or an existing OUT: one line, exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from fts_aerial.bag.errors import BagError
from fts_aerial.bag.scan import WalkEnd

__all__ = ['main']


def _info(args: argparse.Namespace) -> int:
    from fts_aerial.bag.info import bag_info, format_info
    info = bag_info(args.bag)
    print(json.dumps(info.as_dict(), indent=2) if args.json else format_info(info))
    return 0


def _recover(args: argparse.Namespace) -> int:
    from fts_aerial.bag.recover import recover
    result = recover(args.bag, args.out)
    names = ', '.join(f.out.name for f in result.files)
    print(f'recovered {result.messages} messages from {result.source} into {result.out} '
          f'(metadata.yaml, {names})')
    for f in result.files:
        if f.end == WalkEnd.DATA_END:
            dropped = 'nothing dropped: the source was finalised (its summary is written anew)'
        elif f.end == WalkEnd.EOF:
            dropped = 'dropped 0 bytes: the file ends right after an intact record'
        else:
            dropped = f'dropped {f.dropped_bytes} bytes at the torn end: {f.detail}'
        print(f'  {f.source.name}: {f.messages} messages of {f.topics} topics; {dropped}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fts-bag``."""
    p = argparse.ArgumentParser(prog='fts-bag', description='Look inside MCAP bags (rosbag2 '
                                'layout) and recover torn ones.')
    sub = p.add_subparsers(dest='command', required=True, metavar='{info,recover}')
    info = sub.add_parser('info', help='files, size, duration, start/end, counts, and per '
                          'topic type, count, rate and offered QoS')
    info.add_argument('bag', metavar='BAG', help='an .mcap file or a bag directory')
    info.add_argument('--json', action='store_true', help='print JSON')
    info.set_defaults(run=_info)
    rec = sub.add_parser('recover', help='every message up to the last intact record, as a '
                         'finalised bag directory')
    rec.add_argument('bag', metavar='BAG', help='an .mcap file or a bag directory')
    rec.add_argument('-o', '--out', metavar='OUT',
                     help='bag directory to create (default: <BAG>_recovered)')
    rec.set_defaults(run=_recover)
    args = p.parse_args(argv)
    try:
        return int(args.run(args))
    except BagError as exc:
        print(f'fts-bag: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # fts-bag info BAG | head
        return 0


if __name__ == '__main__':
    sys.exit(main())
