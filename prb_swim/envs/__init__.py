"""Layer 4, envs: the swimmers as dm_control reinforcement-learning tasks (issue 16; in progress)."""
