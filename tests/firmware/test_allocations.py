"""The firmware tick allocates nothing that survives it, and nothing inside the kernel.

tracemalloc over 10,000 ticks after warm-up (alloc.py) sees no growth; numba's runtime counters
show exactly one allocation per array argument per call (the boxing of the state, parameter and
sensor arrays, freed on return), nothing more: the compiled tick itself makes no array.
"""

import math

import numpy as np
from alloc import assert_no_allocation, nrt_allocations

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.signals import SENSOR

KERNEL_ARRAYS = 3          # state, parameters, sensor vector


def _ticker():
    fw = Firmware("suboff70", 20)
    fw.set_orders(depth_m=150.0, speed_kn=12.0)
    s = SENSOR.new(0.0)[0]
    s["depth_m"], s["speed_mps"], s["shaft_rpm"], s["hp_air_bar"] = 100.0, 5.0, 33.0, 250.0
    s["mbt_fwd_water_frac"] = s["mbt_aft_water_frac"] = 1.0
    vec = np.array(s.tolist())
    clock = [0.0]

    def tick():
        t = clock[0] = clock[0] + 0.05
        vec[0] = 100.0 + 0.5 * math.sin(0.01 * t)
        fw.tick(t, vec, t)
    return tick


def test_tick_has_no_allocation_growth():
    assert_no_allocation(_ticker(), max_peak=512)


def test_tick_kernel_allocates_only_its_argument_boxes():
    allocs, frees = nrt_allocations(_ticker(), 1000)
    assert allocs == 1000 * KERNEL_ARRAYS and frees == allocs
