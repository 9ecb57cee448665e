"""Single-task RL experts (paper Sec. IV-B): PPO with an ego-attention policy, and the
PPO-MLP / DQN baselines, trained with Stable-Baselines3 on one intersection task each.

- ``attention``: the ego-attention features extractor (paper Fig. policy_network);
- ``model``: build, export and load expert networks (safetensors + JSON, no pickle);
- ``train``: the training script behind ``mtd train-expert``;
- ``policy``: the registered ``expert`` policy, one model per task, routed by task.

The observation normalisation they share with the GPT is ``mtd_ros.core.features``.

May import: every layer up to data (not gpt).
"""
