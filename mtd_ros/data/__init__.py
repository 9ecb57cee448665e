"""The data stage: MCAP bags -> checked episodes -> one offline multi-task dataset.

- ``episodes``: read a bag's topics into whole, checked episodes (and say why any was refused);
- ``dataset``: the trajectory container every learner reads (cloning and GPT training), and its files;
- ``build``: bags -> dataset with the task mix and filters, and the manifest;
- ``record``: a dataset recorded in-process, in resumable chunks; ``relabel``, ``deviations``, ``inprocess``.

The commands are in ``mtd_ros.cli.data``. May import: core, wire, sim, twin, bag, policies, planning, eval, views.
"""
