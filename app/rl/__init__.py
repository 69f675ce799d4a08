"""Training: the vectorised environment over the same World and PathTask, PPO, export."""
