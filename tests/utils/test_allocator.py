"""keep_freed_memory: glibc keeps large freed blocks for reuse instead of returning them to the kernel."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from parkour_torchrl.utils.allocator import keep_freed_memory

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")


@pytest.mark.parametrize("bad", [0, -1, 2**31, 1.5, True, "1GiB"])
def test_a_bad_threshold_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match=r"mmap_threshold must be an int in 1 \.\. 2147483647"):
        keep_freed_memory(bad)


@linux_only
def test_a_freed_large_block_stays_in_the_heap_for_the_next_allocation():
    # In a fresh interpreter (the setting is per process): after keep_freed_memory(), a
    # freed 64 MiB block is free heap memory (mallinfo2's fordblks), not handed back to the
    # kernel as glibc's default does with blocks above its mmap threshold.
    probe = textwrap.dedent(
        """
        import ctypes, sys
        from parkour_torchrl.utils.allocator import keep_freed_memory

        class MallInfo2(ctypes.Structure):
            _fields_ = [(name, ctypes.c_size_t) for name in
                        ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks",
                         "uordblks", "fordblks", "keepcost")]

        libc = ctypes.CDLL("libc.so.6")
        libc.mallinfo2.restype = MallInfo2
        libc.malloc.restype = ctypes.c_void_p
        libc.free.argtypes = [ctypes.c_void_p]
        if sys.argv[1] == "keep":
            assert keep_freed_memory() is True
        size = 64 << 20
        block = libc.malloc(size)
        ctypes.memset(block, 1, size)
        libc.free(block)
        print(libc.mallinfo2().fordblks >= size)
        """
    )
    results = {mode: subprocess.run([sys.executable, "-c", probe, mode], capture_output=True, text=True,
                                    check=True).stdout.strip() for mode in ("keep", "default")}
    assert results == {"keep": "True", "default": "False"}
