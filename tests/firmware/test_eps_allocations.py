"""Every per-tick kernel of the EPS blocks: nothing allocated inside the kernel, nothing kept.

numba's runtime counters show exactly one allocation per array handed over from Python (the
boxing of the argument, freed on return) and none for a record view; inside the firmware's
compiled tick nothing is handed over from Python, so nothing is allocated at all. tracemalloc
over 10,000 calls after warm-up (see alloc.py) shows that a call keeps nothing.
"""

import pytest
from alloc import assert_no_allocation, nrt_allocations
from eps_blocks import per_tick_calls

CALLS = per_tick_calls()


@pytest.mark.parametrize("name", list(CALLS))
def test_no_allocation_growth(name):
    assert_no_allocation(CALLS[name][0], max_peak=4096)


@pytest.mark.parametrize("name", list(CALLS))
def test_kernels_allocate_only_their_argument_boxes(name):
    call, arrays = CALLS[name]
    allocs, frees = nrt_allocations(call, 1000)
    assert allocs == 1000 * arrays and frees == allocs
