"""What this machine offers a run and what the run used of it: the precision and loader workers the
configs default to (``${undemon_cpu_precision:}``, ``${undemon_num_workers:}``), and the CPU time and
hypervisor steal that ``metrics.json`` and the benchmarks record beside a wall time.

Only the standard library is imported at module level (composing a config must not import torch).
"""

from __future__ import annotations

import os
import resource
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def cpu_precision() -> str:
    """``trainer.precision`` for a CPU run: ``bf16-mixed`` where the CPU has native bf16 matrix units
    (AMX or AVX512-BF16, where bf16 convolutions are much faster than fp32), else ``32-true`` (without
    them bf16 is emulated and slower). Used as ``${undemon_cpu_precision:}``."""
    import torch

    native = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    return "bf16-mixed" if native else "32-true"


def num_workers(limit: int = 16) -> int:
    """``data.num_workers`` for a GPU run: one loader worker per core this process may use but one (for
    the main process), at most ``limit``. Used as ``${undemon_num_workers:}``."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(limit, cores - 1))


def live_children_cpu_seconds() -> float:
    """CPU seconds of this process's running ``multiprocessing`` children (data loader workers), which
    ``RUSAGE_CHILDREN`` counts only once they have ended; 0 off Linux (no ``/proc``)."""
    import multiprocessing

    ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    total = 0.0
    for child in multiprocessing.active_children():
        try:  # fields 14, 15 (utime, stime) follow the parenthesised command name
            fields = Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / ticks
        except (OSError, ValueError, IndexError):
            continue
    return total


@dataclass(frozen=True)
class MachineUsage:
    """CPU seconds of this process (and its finished children: data workers, generators) and the
    machine's CPU tick counters, so a wall time can be read against how much CPU the run actually got."""

    cpu_seconds: float
    #: ``(steal, total)`` clock ticks of all CPUs from ``/proc/stat``; ``None`` off Linux.
    ticks: tuple[int, int] | None

    @classmethod
    def now(cls) -> MachineUsage:
        cpu = sum(
            getattr(resource.getrusage(who), field)
            for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
            for field in ("ru_utime", "ru_stime")
        )
        try:  # Linux: "cpu user nice system idle iowait irq softirq steal ..." in clock ticks
            fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
            return cls(cpu, (fields[7], sum(fields[:8])))
        except (OSError, ValueError, IndexError):
            return cls(cpu, None)

    def since(self) -> dict[str, Any]:
        """``cpu_seconds`` used since this snapshot, ``cores``, and ``steal_fraction``: the share of the
        machine's CPU time the hypervisor gave to other guests meanwhile (``None`` off Linux)."""
        end = MachineUsage.now()
        steal = None
        if self.ticks is not None and end.ticks is not None:
            steal = round((end.ticks[0] - self.ticks[0]) / max(1, end.ticks[1] - self.ticks[1]), 3)
        return {
            "cpu_seconds": round(end.cpu_seconds - self.cpu_seconds, 1),
            "cores": os.cpu_count(),
            "steal_fraction": steal,
        }
