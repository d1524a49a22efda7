"""The closed loop: the taxi dynamics, the rollout engine and its jobs, the dm_env / gymnasium task."""
