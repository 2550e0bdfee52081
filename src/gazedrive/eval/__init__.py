"""Evaluation: Table 1 offline, saliency metrics and baselines, closed-loop driving, statistics."""
