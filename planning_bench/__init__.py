"""Benchmarks and their fixtures (``hplan bench ...``), kept out of the deployable node packages.

* ``planning_bench.supervision``: the supervision solver on recorded cycle sequences;
* ``planning_bench.recording``: replay and recording throughput.

Benchmarks may import every package of the stack; nothing deployable imports this one.
"""
