"""subeps firmware: the fixed-rate EPS and autopilot, over preallocated state.

Building blocks, one idea per module; each class preallocates in ``__init__`` and its per-tick
methods only write into that state (no allocation that outlives a call, no I/O, no clock
reads: time is an input) and never raise:

* ``validate``        sensor frame validation (ranges from ``sensor_limits.toml``)
* ``schedule``        coefficient and gain tables on speed
* ``prefilter``       second-order command prefilter
* ``pid``             PID with anti-windup and a gain-scheduling hook
* ``nn``              the modelling-error network: float online form, quantised form, files
* ``estimator``       limit-parameter estimator (linear model + compensator + network)
* ``fixed_point``     dynamic-trim limit solver
* ``command_limiter`` command limiting with rate limits, hysteresis and protection tiers
"""
