"""The core: what every layer shares and nothing else depends on: the tasks and actions, the scenario's
configuration (without highway-env), parameter parsing, provenance, the observation normalisation, process
statistics, and the engines the in-process jobs run on (a local pool, Dask, Ray).

Imports no other layer of mtd_ros.
"""
