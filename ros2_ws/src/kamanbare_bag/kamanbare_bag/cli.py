"""``kamanbare-bag``: record, play, info, reindex.

``ros2 run kamanbare_bag record|play|info|reindex ...`` runs the same commands (one executable each).

Bad input ends with one ``kamanbare-bag: error: ...`` line naming the file (and byte offset where it
applies) and exit code 2, never with a traceback.
"""

from __future__ import annotations

import argparse
import sys

from . import bagformat as bf


def _split_ros_args(argv):
    """Split off ``--ros-args ...`` (kept for rclpy.init) from our own arguments."""
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        rest = argv[i:]
        end = rest.index('--') if '--' in rest else len(rest)
        return argv[:i] + rest[end + 1:], ['prog'] + rest[:end]
    return argv, None


def build_parser():
    from . import play, record
    p = argparse.ArgumentParser(prog='kamanbare-bag', description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest='command', required=True)
    record.add_arguments(sub.add_parser('record', help='record topics into a rosbag2 MCAP directory'))
    play.add_arguments(sub.add_parser('play', help='replay a bag with its original timing'))
    sub.add_parser('info', help='print a summary of a bag, like ros2 bag info').add_argument('bag')
    sub.add_parser('reindex', help='rebuild metadata.yaml (and the summary of truncated files)').add_argument('bag')
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    argv, ros_args = _split_ros_args(argv)
    args = build_parser().parse_args(argv)
    args.ros_args = ros_args
    try:
        if args.command == 'info':
            print(bf.format_info(args.bag))
        elif args.command == 'reindex':
            meta = bf.reindex(args.bag, log=lambda m: print(m, flush=True))
            info = meta['rosbag2_bagfile_information']
            print(f'Reindexed {args.bag}: {info["message_count"]} messages in '
                  f'{len(info["relative_file_paths"])} file(s)')
        elif args.command == 'record':
            from .record import main as record_main
            return record_main(args)
        elif args.command == 'play':
            from .play import main as play_main
            return play_main(args)
    except bf.BagError as e:
        print(f'kamanbare-bag: error: {e}', file=sys.stderr, flush=True)
        return 2
    except OSError as e:
        print(f'kamanbare-bag: error: {e.filename or ""}: {e.strerror or e}', file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


def _command(name):
    def run(argv=None) -> int:
        return main([name, *(sys.argv[1:] if argv is None else argv)])
    run.__name__ = f'{name}_main'
    run.__doc__ = f'``ros2 run kamanbare_bag {name} ...``: ``kamanbare-bag {name} ...``.'
    return run


record_main = _command('record')
play_main = _command('play')
info_main = _command('info')
reindex_main = _command('reindex')


if __name__ == '__main__':
    sys.exit(main())
