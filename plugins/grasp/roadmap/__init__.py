"""Probabilistic-roadmap planning for an arm (seed 004's PRM) and the ``prm`` planner."""
