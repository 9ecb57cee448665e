"""The twin: the intersection's dynamics as array code over a batch of episodes (``TwinBatch``), the same
scenario and road as ``sim`` without highway-env, for training, search and data; the reported tables stay on
highway-env. ``road`` (the lanes as arrays), ``state`` (B episodes x vehicle slots), ``dynamics`` (one frame),
``kernels`` (the frame's compiled loops), ``traffic`` (set-up, spawns, tows), ``batch`` (the decision step),
``export`` (a highway-env state into a row), ``vector`` (the batch as a gymnasium or SB3 vector env, for
learners).

May import: core, wire, sim (``export`` only, lazily: the twin runs without highway-env).
"""
