"""The sections of ``scripts/benchmark.py``, one module each (its docstring describes them); :mod:`.common`
holds the PD policy, the step timer and the results every section records into."""
