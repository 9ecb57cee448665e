"""The core: what every layer shares and nothing else depends on: the tasks and actions, the scenario's
configuration (without highway-env), parameter parsing, provenance, the observation normalisation, process
statistics, the engines the in-process jobs run on (a local pool, Dask, Ray), and what the compiled loops share.

Imports no other layer of mtd_ros.
"""
