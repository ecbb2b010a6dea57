"""Drone policies (heuristic, Levy, Q-network, fusion). numpy only, no torch."""
