"""Memory budgets: how many links and elements a bake may hold, from the memory available when it starts.

A budget the user sets is held to the memory too (a trimmed one is a warning, not an error), and 0
means the memory alone decides.
"""
from __future__ import annotations

import os

# peak bytes per link while refining (links, their errors, the transport's copies): the
# 20k-triangle bench peaked at 9.6 GB with 26.4M links
BYTES_PER_LINK = 400
# per element: the hierarchy's 162 bytes (triangle, frames, tree) twice while it grows, the
# solve's patch vectors (2 sides x 3 channels x ~8 vectors of float64) and push-pull's pairs
BYTES_PER_ELEMENT = 1000
LINK_SHARE = 0.5  # of the memory available when the bake starts
ELEMENT_SHARE = 0.1
MIN_LINK_BUDGET = 100_000
MIN_ELEMENT_BUDGET = 10_000


def available_memory() -> int:
    """Bytes of memory available now (Linux MemAvailable, else free pages, else assume 8 GiB)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return 8 << 30


def _budget(asked: int, share: float, unit: int, floor: int, memory: int | None) -> tuple[int, bool]:
    cap = max(int(share * (available_memory() if memory is None else memory) / unit), floor)
    asked = int(asked)
    return (cap, False) if asked <= 0 else (min(asked, cap), asked > cap)


def link_budget(max_links: int = 0, memory: int | None = None) -> tuple[int, bool]:
    """(the most links a bake may hold, whether the memory trimmed ``max_links``); 0 = from memory."""
    return _budget(max_links, LINK_SHARE, BYTES_PER_LINK, MIN_LINK_BUDGET, memory)


def element_budget(max_elements: int = 0, memory: int | None = None) -> tuple[int, bool]:
    """(the most elements a bake may make, whether the memory trimmed ``max_elements``); 0 = from memory."""
    return _budget(max_elements, ELEMENT_SHARE, BYTES_PER_ELEMENT, MIN_ELEMENT_BUDGET, memory)
