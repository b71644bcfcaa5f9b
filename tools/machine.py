"""One line naming the machine a benchmark ran on (for benchmark reports)."""

from __future__ import annotations

import os
import platform


def describe() -> str:
    """CPU model, core count, OS and Python, e.g. 'AMD EPYC 7B13, 2 cores, Linux 6.1, CPython 3.11.7'."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
            f"{platform.python_implementation()} {platform.python_version()}")
