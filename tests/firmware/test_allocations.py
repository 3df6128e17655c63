"""Every per-tick method of the EPS and autopilot blocks: no allocation that survives a call.

tracemalloc over 10,000 calls after warm-up (see alloc.py). Methods in plain Python must also
make no NumPy temporaries (a small transient peak); compiled kernels additionally must not
allocate inside the kernel: numba's own runtime counters show exactly one allocation per array
argument per call (the boxing of the argument, freed on return), nothing more.
"""

import pytest
from alloc import assert_no_allocation
from eps_blocks import per_tick_calls
from numba.core.runtime import _nrt_python, rtsys

CALLS = per_tick_calls()

# arrays handed to compiled kernels per call (each costs one numba runtime allocation)
KERNEL_ARRAYS = {
    "OnlineNetwork.forward": 2, "OnlineNetwork.predict": 2, "OnlineNetwork.update": 1,
    "QuantisedNetwork.predict": 5, "SensorValidator.validate": 4,
    "LimitParameterEstimator.update": 2,
    "LimitParameterEstimator.upper_limit_command (warm)": 2,
}
PURE_PYTHON = ("PID.update", "CommandPrefilter.update", "SpeedSchedule.at",
               "LimitParameterEstimator.dynamic_trim", "ChannelLimiter.update",
               "CommandLimiter.update (3 channels)")


@pytest.mark.parametrize("name", list(CALLS))
def test_no_allocation_growth(name):
    assert_no_allocation(CALLS[name], max_peak=160 if name in PURE_PYTHON else 512)


@pytest.mark.parametrize("name", list(KERNEL_ARRAYS))
def test_kernels_allocate_only_their_argument_boxes(name):
    call = CALLS[name]
    call()
    enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        for _ in range(1000):
            call()
        after = rtsys.get_allocation_stats()
    finally:
        if not enabled:
            _nrt_python.memsys_disable_stats()
    assert after.alloc - before.alloc == 1000 * KERNEL_ARRAYS[name]
    assert after.alloc - before.alloc == after.free - before.free
