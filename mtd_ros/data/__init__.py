"""The data stage: MCAP bags -> checked episodes -> one offline multi-task dataset.

- ``episodes``: read a bag's topics into whole, checked episodes (and say why any was refused);
- ``dataset``: the trajectory container every learner reads (cloning and GPT training), and its files;
- ``build``: bags -> dataset with the task mix and filters, and the manifest;
- ``cli``: ``mtd dataset build / info``.
"""
