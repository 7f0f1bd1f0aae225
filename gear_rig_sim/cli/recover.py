"""
Recover: make a bag whose recorder was killed readable again (no ROS needed).

    ros2 run gear_rig_sim recover <bag> [--delete-original] [--compression zstd|lz4|none]

Rebuilds the damaged .mcap files indexed (:func:`gear_rig_sim.bag.recover.recover_bag`), then
metadata.yaml, and rewrites summary.json with the recovered counts and the dte_batch sequence
check (``closed_cleanly: false``; the old summary, if any, kept inside it). An intact bag (every
file finished, metadata.yaml in agreement) is left untouched. Nothing here imports rclpy.

Exit codes: 0 recovered, or intact already; 1 the recovery itself failed (e.g. the disk is
full); 2 bad input: the path does not exist, is not a bag directory, holds no .mcap files, or
holds a file that is not MCAP (nothing is changed then).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..bag.layout import COMPRESSIONS, BagError
from ..bag.recover import BagInputError, check_bag, is_intact, recover_bag
from ..bag.summary import LOG_TIME_RULE, read_summary, summarize_bag, write_summary
from ..common.interface import DTE_BATCH


def _write_summary(ns, report):
    """Write summary.json with the recovered counts; print the line that reports the recovery."""
    topics = summarize_bag(ns.bag, (ns.dte_topic,))
    old = read_summary(ns.bag)
    summary = {
        'bag': str(Path(ns.bag).resolve()),
        'closed_cleanly': False,
        'recovered': report,
        'message_count': sum(t['messages'] for t in topics.values()),
        'payload_bytes': sum(t['bytes'] for t in topics.values()),
        'dropped': sum(t.get('sequence', {}).get('dropped', 0) for t in topics.values()),
        'topics': topics,
        'log_time_rule': LOG_TIME_RULE,
    }
    if old:
        summary['summary_before_recovery'] = old
    write_summary(ns.bag, summary)
    print(f'recovered {ns.bag}: {summary["message_count"]} messages in '
          f'{len([f for f in report["files"] if "dropped" not in f.get("action", "")])} file(s); '
          + ', '.join(f'{k} {v["messages"]}' for k, v in topics.items()))


def main(argv=None) -> int:
    """``recover <bag>``: rebuild indexed .mcap files and metadata.yaml after a SIGKILL."""
    parser = argparse.ArgumentParser(
        prog='recover', description='Make a bag whose recorder was killed readable again: every '
        'message of every complete chunk is kept; the chunk being written at the kill is lost. '
        'An intact bag is left as it is.',
        epilog='exit codes: 0 recovered or already intact, 1 the recovery failed, 2 bad input '
        '(no such path, not a bag, a file that is not MCAP; nothing is changed)')
    parser.add_argument('bag', help='bag directory (the one with metadata.yaml / .mcap files)')
    parser.add_argument('--delete-original', action='store_true',
                        help='do not keep damaged files as <file>.mcap.truncated')
    parser.add_argument('--compression', default='zstd', choices=sorted(COMPRESSIONS))
    parser.add_argument('--dte-topic', default=f'/{DTE_BATCH}',
                        help='topic whose sequence numbers are checked for gaps')
    ns = parser.parse_args(argv if argv is not None else sys.argv[1:])
    try:
        check_bag(ns.bag)
        intact = is_intact(ns.bag)
        if intact is not None:
            print(f'recover: {ns.bag} is intact ({intact} messages, every file indexed); '
                  'nothing changed')
            return 0
        report = recover_bag(ns.bag, keep_original=not ns.delete_original,
                             compression=ns.compression)
        _write_summary(ns, report)
    except BagInputError as exc:
        print(f'recover: error: {exc}', file=sys.stderr)
        return 2
    except (BagError, OSError) as exc:
        print(f'recover: error: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
