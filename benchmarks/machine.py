"""What the benchmarks say about the machine while they run: CPU taken by other processes, and the processes
and memory of a run (/proc)."""

from __future__ import annotations

import os
import resource


def busy_cpu_seconds() -> tuple[float, float] | None:
    """(CPU seconds used by the whole machine, by this process) so far; None without /proc/stat."""
    try:
        with open("/proc/stat") as fh:
            user, nice, system, _idle, _iowait, irq, softirq = (int(v) for v in fh.readline().split()[1:8])
    except (OSError, ValueError):
        return None
    own = resource.getrusage(resource.RUSAGE_SELF)
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK"), own.ru_utime + own.ru_stime


def contention_warning(start: tuple[float, float] | None, wall: float) -> str | None:
    """A warning when other processes took more than 10 % of a core on average during the run."""
    end = busy_cpu_seconds()
    if start is None or end is None:
        return None
    others = (end[0] - start[0]) - (end[1] - start[1])
    if others <= 0.1 * wall:
        return None
    return (
        f"WARNING: other processes used {others:.0f} CPU-s during this {wall:.0f} s run on "
        f"{os.cpu_count()} cpus: the times above are not reliable, rerun on an idle machine"
    )


def child_map() -> dict[int, list[int]]:
    """{pid: the pids of its children} of every process now (one pass over /proc)."""
    kids: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    kids.setdefault(int(f.read().rsplit(")", 1)[1].split()[1]), []).append(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return kids


def descendants(pid: int) -> list[int]:
    """``pid`` and every process below it."""
    kids, out, todo = child_map(), [], [pid]
    while todo:
        out.append(todo.pop())
        todo.extend(kids.get(out[-1], []))
    return out


def smaps_kb(pid: int, *fields: str) -> int:
    """The sum of ``fields`` ("Pss:", "Private_Dirty:", ...) of /proc/PID/smaps_rollup, kB; 0 for a process
    gone."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            return sum(int(line.split()[1]) for line in f if line.startswith(fields))
    except OSError:
        return 0
