"""MTD-GPT (paper Sec. IV-C): ``model`` (GPTConfig, PRESETS, the GPT), ``checkpoint`` (safetensors + JSON),
``train`` (``mtd train-gpt``: the loop, over ``config`` (TrainConfig), ``windows`` (the window sampler) and
``snapshots`` (resume, init), and ``distributed`` (the ranks under torchrun)), ``inference`` (exact cached
decoding, its one-token step compiled in ``kernel``), ``policy`` (the registered ``gpt``), ``ship`` (the checkpoint
inside the package).

May import: every layer up to data (not experts).
"""
