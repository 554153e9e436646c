"""The end-to-end agent: DDPG from camera images (networks, replay, noise, agent, training loop)."""
