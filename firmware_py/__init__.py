"""subeps firmware: the fixed-rate EPS and autopilot, over preallocated state.

Building blocks, one idea per module. A block declares its parameters and state as typed
records (``record``) and updates them with compiled kernels that allocate nothing, read no
clock (time is an input) and never raise:

* ``signals``         the signal vocabulary: groups and enums shared with the ICD
* ``record``, ``arith`` the record framework and the scalar helpers of the kernels
* ``validate``        sensor frame validation (ranges from ``sensor_limits.toml``)
* ``schedule``        gain tables on speed (the autopilot's)
* ``prefilter``       second-order command prefilter
* ``pid``             PID with anti-windup and a gain-scheduling hook
* ``network``         the online float network of the model error and its update law
* ``quantised``       the quantised (int8) network of the model error's prior
* ``quantiser``, ``weights`` float → quantised with a stated bound; weights files (tools)
* ``model_error``     the EPS's model error Δ̂: quantised prior + online network
* ``dynamic_trim``    the dynamic-trim limit solver (fixed-point iteration)
* ``estimator``       limit-parameter estimator (linear model + compensator + Δ̂)
* ``limiter``         command limiting with rate limits and hysteresis
* ``override``        the operator's override of the soft limits
* ``eps``             the envelope protection: the channels, their limits and the status
"""
