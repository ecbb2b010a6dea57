"""The world: fire, pheromones, drone bodies, rewards, metrics. Pure numpy, no I/O."""
