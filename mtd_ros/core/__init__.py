"""The core: what every layer shares and nothing else depends on: the tasks and actions, the scenario's
configuration (without highway-env), parameter parsing, provenance, the observation normalisation and process
statistics.

Imports no other layer of mtd_ros.
"""
