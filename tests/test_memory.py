"""A pair worker keeps the memory it frees (starfx.engine.run.memory)."""

import platform
import subprocess
import sys

import pytest

PROBE = """
import sys
import numpy as np
from starfx.engine.run.memory import keep_freed_memory
if sys.argv[1] == "kept":
    keep_freed_memory()
array = np.ones(64 << 20, np.uint8)  # 64 MB: glibc would map it on its own
address = array.ctypes.data
for line in open("/proc/self/maps"):
    span, *rest = line.split()
    low, high = (int(part, 16) for part in span.split("-"))
    if low <= address < high:
        print(rest[-1] if len(rest) == 5 else "anonymous")
core = np._core if hasattr(np, "_core") else np.core
print(core.multiarray._set_madvise_hugepage(True))
"""


def probe(mode: str) -> list[str]:
    answer = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    )
    return answer.stdout.split()


@pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
    reason="the heap policy is glibc's; elsewhere keep_freed_memory changes nothing",
)
def test_large_arrays_come_from_the_heap_in_small_pages():
    region, huge_pages = probe("kept")
    assert region == "[heap]"
    assert huge_pages == "False"
    region, huge_pages = probe("default")
    assert region == "anonymous"  # its own mapping, given back when freed
    assert huge_pages == "True"
