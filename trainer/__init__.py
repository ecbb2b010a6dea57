"""Learning the shared Q-network (PyTorch)."""
