"""
Recorder soak: sim_node at real time and recorder_node for 10 minutes, zero drops, flat memory.

Not run by bench/run_all.py (it is not named bench_*.py): it takes --minutes of wall time
(default 10). The sim runs at real_time_factor 1 (every topic every 10 ms tick, 600 msg/s,
about 0.8 MB/s); drops are measured with the dte_batch sequence numbers and the DDS loss
counters, memory by sampling the recorder's RSS every 10 s. "Flat" means the RSS at the end
is within --rss-slack MB of the RSS after the first minute.

Run: python bench/soak_recorder.py [--minutes 10] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_recorder import bench_end_to_end, machine     # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--rss-slack', type=float, default=20.0, help='allowed RSS growth [MB]')
    ap.add_argument('--json', help='write the results here')
    args = ap.parse_args(argv)
    print(f'machine: {machine()}', flush=True)
    if 'ROS_DOMAIN_ID' not in os.environ:
        from gear_rig_sim.common.ros_domain import claim_domain_id
        domain, lock = claim_domain_id()
        globals()['_domain_lock'] = lock
        os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    r = bench_end_to_end(args.minutes * 60.0, dict(os.environ), real_time_factor=1.0,
                         rss_every=10.0)
    samples = [s for s in r['rss_samples'] if s[1] is not None]
    after_1min = next((s[1] for s in samples if s[0] >= 60.0), samples[0][1] if samples else None)
    end = samples[-1][1] if samples else None
    flat = after_1min is not None and end is not None and end - after_1min <= args.rss_slack
    print(f'soak {args.minutes:g} min at real time: {r["ticks"]} ticks '
          f'({r["sim_seconds"]:.1f} s sim, x{r["real_time_factor_achieved"]:.3f}), '
          f'{r["messages"]} messages, {r["msg_per_s"]:.0f} msg/s, {r["MB_per_s"]:.2f} MB/s, '
          f'dropped {r["dropped"]}, dte_batch sequence {r["sequence"]}')
    print(f'recorder RSS: {after_1min} MB after 1 min, {end} MB at the end, peak '
          f'{r["recorder_peak_rss_MB"]} MB -> {"flat" if flat else "GROWING"}')
    print(f'per topic: {r["per_topic"]}')
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2))
    ok = r['dropped'] == 0 and r['sequence']['gaps'] == 0 and r['sequence']['first'] == 1 and flat
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
