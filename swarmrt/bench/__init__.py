"""``swarmrt bench``: how fast and how steady the runtime is on this machine.

Modules: :mod:`~swarmrt.bench.scenarios` (N-robot topologies), :mod:`~swarmrt.bench.runs`
(lockstep, in-process and real-time runs, peak RSS), :mod:`~swarmrt.bench.transport` (estimate
latency and throughput: swarmrt's receive path, bare zenoh-python, ZeroMQ, Cyclone DDS),
:mod:`~swarmrt.bench.report` (machine description, console tables, JSON, Markdown) and
:mod:`~swarmrt.bench.suite` (:func:`~swarmrt.bench.suite.run_bench`, what the command runs).
"""
