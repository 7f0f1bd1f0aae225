"""What the benchmark scripts share: a one-line description of the machine they ran on."""
from __future__ import annotations

import os
import platform


def machine(extra: str = '') -> str:
    """Cores, CPU model and load average (the numbers depend on all three)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in open('/proc/cpuinfo'):
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    load = ', '.join(f'{x:.2f}' for x in os.getloadavg())
    return f'{os.cpu_count()} cores ({cpu}), load average {load}' + (f'; {extra}' if extra else '')
